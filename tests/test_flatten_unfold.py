"""Ripple unfolding (eq. 4-3..4-11) and the exact layout of a flat edge-length metric."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formulations.flatten import FlattenProblem, distortion
from formulations.flatten import meshes as M
from formulations.flatten.unfold import average_copies, layout_lengths, ripple_unfold


@st.composite
def developable_strips(draw):
    kind = draw(st.sampled_from(["cylinder", "cone"]))
    n_a, n_b = draw(st.integers(3, 9)), draw(st.integers(3, 9))
    angle = draw(st.floats(0.2, 4.0))
    if kind == "cylinder":
        return M.cylinder_strip(radius_mm=draw(st.floats(2, 200)), angle_rad=angle,
                                length_mm=draw(st.floats(1, 100)), n_along=n_a, n_around=n_b)
    r0 = draw(st.floats(1, 50))
    return M.cone_strip(r_min_mm=r0, r_max_mm=r0 + draw(st.floats(1, 100)), slope_rad=draw(st.floats(0.0, 1.2)),
                        angle_rad=angle, n_radial=n_a, n_around=n_b)


@settings(max_examples=40, deadline=None)
@given(developable_strips())
def test_unfolding_a_developable_strip_preserves_every_edge_length(mesh):
    v, f = mesh
    p = FlattenProblem(v, f)
    copies, order = ripple_unfold(p)
    assert sorted(order.tolist()) == list(range(p.n_faces))          # every face placed once
    uv = average_copies(p, copies)
    spread = np.max(np.linalg.norm(copies - uv[p.faces], axis=2))
    L = p.lengths_3d
    assert spread <= 1e-9 * L.max() * p.n_faces                     # the copies coincide
    assert np.max(np.abs(p.lengths_2d(uv) - L) / L) < 1e-8
    assert distortion(v, f, uv)["flips"] == 0


def test_averaging_copies_on_a_curved_patch_leaves_gaps_the_relaxation_must_close():
    p = FlattenProblem(*M.hemisphere())
    copies, _ = ripple_unfold(p)
    uv = average_copies(p, copies)
    assert np.max(np.linalg.norm(copies - uv[p.faces], axis=2)) > 0.01   # not flat: copies disagree


def test_layout_of_3d_lengths_is_exact_only_when_flat():
    flat = FlattenProblem(*M.cylinder_strip(n_along=5, n_around=6))
    uv, spread = layout_lengths(flat, flat.lengths_3d)
    assert spread < 1e-9 and np.allclose(flat.lengths_2d(uv), flat.lengths_3d, rtol=1e-9)
    curved = FlattenProblem(*M.hemisphere())
    _, spread = layout_lengths(curved, curved.lengths_3d)
    assert spread > 1e-3
