"""5-axis head kinematics: FK/IK round trips, branch continuity, the pole, limits, frames."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybridfab.errors import UserError
from hybridfab.kinematics import (
    HeadGeometry,
    check_limits,
    fk,
    ik,
    ik_path,
    to_machine_frame,
    wrap_c,
)
from hybridfab.machine import load_machine

D = (0.0, 100.0, 120.0)


@st.composite
def poses(draw):
    """A tip in the gantry's work volume and a unit tool axis in the upper hemisphere."""
    tip = np.array([draw(st.floats(0, 1500)), draw(st.floats(0, 1800)), draw(st.floats(0, 360))])
    polar = draw(st.floats(0, math.radians(89)))
    azim = draw(st.floats(-math.pi, math.pi))
    a = np.array([math.sin(polar) * math.cos(azim), math.sin(polar) * math.sin(azim), math.cos(polar)])
    prev = (draw(st.floats(-20, 20)), draw(st.floats(-1.5, 1.5)))
    return tip, a, prev


@settings(max_examples=300, deadline=None)
@given(poses())
def test_fk_of_ik_is_the_pose(pose):
    tip, a, prev = pose
    q = ik(tip[None], a[None], D, prev)
    t2, a2 = fk(q, D)
    assert np.max(np.abs(t2[0] - tip)) < 1e-9
    assert np.max(np.abs(a2[0] - a)) < 2e-9  # a vertical tool within 1e-9 is held exactly vertical


@settings(max_examples=300, deadline=None)
@given(st.floats(-10, 10), st.floats(-1.5, 1.5), st.floats(0, 1500), st.floats(0, 1800), st.floats(0, 360))
def test_ik_of_fk_recovers_the_joints(tz, ty, x, y, z):
    if abs(ty) < 1e-6:
        ty = 0.3  # at the pole theta_z is free by definition; tested separately
    q = np.array([[x, y, z, tz, ty]])
    tip, a = fk(q, D)
    q2 = ik(tip, a, D, prev=(tz + 0.01, ty - 0.01))
    assert np.max(np.abs(q2 - q)) < 1e-9


def test_other_branch_without_prev_is_equivalent():
    q = np.array([[100.0, 200.0, 50.0, 2.5, -0.4]])
    tip, a = fk(q, D)
    q2 = ik(tip, a, D, prev=(0.0, 0.0))
    t2, a2 = fk(q2, D)
    assert np.allclose(t2, tip, atol=1e-9) and np.allclose(a2, a, atol=1e-12)


def test_vertical_tool_holds_theta_z():
    tip = np.array([[500.0, 500.0, 100.0]] * 3)
    a = np.array([[0, 0, 1.0], [1e-13, 0, 1.0], [1e-10, -1e-10, 1.0]])
    q = ik(tip, a, D, prev=(0.7, 0.0))
    assert np.allclose(q[:, 3], 0.7) and np.allclose(q[:, 4], 0.0, atol=1e-9)
    t2, _ = fk(q, D)
    assert np.allclose(t2, tip, atol=1e-9)


def _pole_path(miss_deg: float, n=201):
    """Tip steps 0.2 mm along x while the tool tilts -30 -> +30 deg about y, missing the pole
    by ``miss_deg`` about x."""
    x = np.arange(n) * 0.2
    tilt = np.radians(np.linspace(-30, 30, n))
    miss = math.radians(miss_deg)
    a = np.c_[np.sin(tilt) * math.cos(miss), np.full(n, math.sin(miss)), np.cos(tilt) * math.cos(miss)]
    tip = np.c_[500 + x, np.full(n, 600.0), np.full(n, 100.0)]
    return tip, a


@pytest.mark.parametrize("miss_deg", [0.0, 0.5, 1.0, 3.0, 4.9, 6.0, 10.0])
def test_path_through_the_pole_has_no_theta_z_jump(miss_deg):
    tip, a = _pole_path(miss_deg)
    res = ik_path(tip, a, D)
    step = np.degrees(np.abs(np.diff(res.joints[:, 3])))
    seg = np.linalg.norm(np.diff(tip, axis=0), axis=1)
    # what the normal itself requires: the change of its azimuth (mod 180 deg, either branch)
    az = np.degrees(np.diff(np.arctan2(a[:, 1], a[:, 0]))) % 180.0
    required = np.minimum(az, 180.0 - az)
    assert step.max() <= max(2.0 * seg.max() / 0.2, required.max()) + 1e-9, step.max()
    if miss_deg <= 1.0:  # through (or within 1 deg of) the pole: never over 2 deg per 0.2 mm
        assert np.all(step <= 2.0 * seg / 0.2 + 1e-9), step.max()
    # the gantry does not swing round: no XY jump much beyond the tip step + tilt change
    xy_step = np.linalg.norm(np.diff(res.joints[:, :2], axis=0), axis=1)
    assert xy_step.max() < 10.0  # a 180 deg flip would move it 200 mm
    t2, a2 = fk(res.joints, D)
    assert np.max(np.abs(t2 - tip)) < 1e-9
    # the axis error is bounded by the small tilt inside the ramp cone (5 deg)
    assert res.axis_error_deg.max() <= 5.0
    if miss_deg >= 5.0:
        assert res.axis_error_deg.max() < 1e-9  # far from the pole the normal is followed exactly


def test_naive_atan2_would_jump_at_the_pole():
    """The failure the ramp prevents: per-point atan2 without memory flips theta_z by 180 deg."""
    tip, a = _pole_path(0.0)
    q = np.array([ik(t[None], v[None], D, prev=(0.0, 0.0))[0] for t, v in zip(tip, a)])
    naive_tz = np.arctan2(a[:, 1], a[:, 0])
    assert np.degrees(np.max(np.abs(np.diff(naive_tz)))) > 170
    assert q.shape == (len(tip), 5)


def test_regular_path_follows_the_normal_exactly():
    t = np.linspace(0, 2 * np.pi, 400)
    a = np.c_[0.5 * np.cos(t), 0.5 * np.sin(t), np.full_like(t, math.sqrt(0.75))]
    tip = np.c_[500 + 20 * np.cos(t), 500 + 20 * np.sin(t), np.full_like(t, 50.0)]
    res = ik_path(tip, a, D)
    assert res.axis_error_deg.max() < 1e-6
    # the loop unwinds: theta_z gains a full turn instead of wrapping
    assert abs(res.joints[-1, 3] - res.joints[0, 3] - 2 * np.pi) < 1e-6
    assert np.all(wrap_c(res.joints[:, 3]) >= 0) and np.all(wrap_c(res.joints[:, 3]) < 2 * np.pi)


def test_limits_name_the_first_offending_point():
    head = HeadGeometry.from_machine(load_machine("hybrid-gantry"))
    q = np.array([[10.0, 10.0, 10.0, 0.0, 0.0], [10.0, -150.0, 10.0, 0.0, 0.0], [-5.0, 10, 10, 0, 0]])
    with pytest.raises(UserError, match="path point 1.*axis Y"):
        check_limits(q, head)
    tilt = np.array([[10.0, 10.0, 10.0, 0.0, math.radians(95)]])
    with pytest.raises(UserError, match="tilt"):
        check_limits(tilt, head)
    check_limits(q[:1], head)


def test_frame_transform():
    pose = np.eye(4)
    c, s = math.cos(0.3), math.sin(0.3)
    pose[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    pose[:3, 3] = [100, 200, 0]
    p, n = to_machine_frame(np.array([[1.0, 0, 0]]), np.array([[1.0, 0, 0]]), pose, (5, 0, 2))
    assert np.allclose(p, [[100 + c + 5, 200 + s, 2]]) and np.allclose(n, [[c, s, 0]])
    with pytest.raises(UserError, match="rigid"):
        to_machine_frame(p, n, np.diag([2.0, 1, 1, 1]))
