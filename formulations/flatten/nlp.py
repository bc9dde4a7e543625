"""The thesis' flattening (§4.2, eq. 4-12..4-15) as CasADi NLPs. Builds the models; does not solve them.

Two formulations of the same problem:

:func:`build_nlp_lengths` (the thesis' edge-based flattening, used for disks)
    variables: the 2D edge lengths l (E,), mm; objective C = Σ_e w_e (L_e − l_e)² (eq. 4-12);
    constraints: at every interior vertex the corner angles (law of cosines from l) sum to 2π
    (eq. 4-13/4-14, equality); l_e ≥ length_margin·L_e (eq. 4-15, variable bounds); every
    triangle inequality holds with a margin (positive area, no flip). A metric satisfying them
    is flat, and a flat metric on a disk lays out in the plane exactly
    (:func:`formulations.flatten.unfold.layout_lengths`), so these constraints are genuine and
    well-posed (non-zero gradients).

:func:`build_nlp` (2D coordinates, used for patches with holes, whose flat metric may not close)
    variables x = [u; v], (2n,), mm; objective C as above.
    Constraints, in the order of ``g``:

1. angle sums (eq. 4-13/4-14, only with ``angle_sums=True``, see the note): for every
   interior vertex, Σ of its corner angles atan2(a × b, a · b) = 2π (equality);
2. positive lengths (eq. 4-15): l_e² ≥ (length_margin · L_e)²;
3. positive areas (no flip): signed area a_t ≥ area_margin · A_t.

Both are sparse expression graphs (the lengths model: MX with a mapped scalar corner function;
the coordinates model: SX vectorised over edges and faces), sums through sparse matrices, so
CasADi's Jacobian and Hessian are exact and sparse: no dense matrix of the mesh's size is formed. Rigid motions are removed by fixing one boundary vertex and
the v coordinate of one of its neighbours (variable bounds).

Note: in 2D coordinates the angle sum of a flip-free fan is exactly 2π·k, so constraint 1 is
locally constant (its Jacobian rows are zero) wherever constraint 3 holds; IPOPT regularises
such rows badly (measured: Infeasible_Problem_Detected / no convergence on every test patch),
so this model leaves it out by default (``angle_sums=True`` puts it in); positive areas imply
it for a fan that winds once, and ``FlattenProblem.violations`` checks it at the answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from formulations.errors import Unsupported
from formulations.flatten.problem import FlattenProblem


@dataclass
class FlattenNlp:
    """The built model: casadi symbols and bounds, ready for ``casadi.nlpsol``."""

    x: object            # casadi.SX or MX: (2n,) coordinates or (E,) lengths
    f: object            # scalar expression
    g: object            # (k,) constraint expressions
    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    n_angle: int
    n_length: int
    n_area: int


def to_casadi(M: sp.spmatrix):
    """A scipy sparse matrix as a casadi DM with the same sparsity (no densification)."""
    import casadi as ca

    M = sp.csc_matrix(M)
    M.sort_indices()
    sparsity = ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist())
    return ca.DM(sparsity, M.data.tolist())


def _selector(idx_a: np.ndarray, idx_b: np.ndarray, n: int) -> sp.csr_matrix:
    """Rows x[idx_a] − x[idx_b] as a sparse (len, n) matrix."""
    k = len(idx_a)
    rows = np.r_[np.arange(k), np.arange(k)]
    return sp.csr_matrix((np.r_[np.ones(k), -np.ones(k)], (rows, np.r_[idx_a, idx_b])), shape=(k, n))


def build_nlp(problem: FlattenProblem, uv_start: np.ndarray, *, angle_sums: bool = False,
              length_margin: float = 1e-3, area_margin: float = 1e-4) -> FlattenNlp:
    """The NLP of eq. 4-12..4-15 plus positive areas; ``uv_start`` fixes the pinned coordinates."""
    import casadi as ca

    if problem.cost is not None:
        raise Unsupported("the flatten NLP encodes the EBF energy only; a custom cost callable "
                          "cannot be written as a CasADi expression (use a heuristic solver)")
    n, f, e = problem.n, problem.faces, problem.edges
    x = ca.SX.sym("x", 2 * n)
    u, v = x[:n], x[n:]

    De = to_casadi(_selector(e[:, 1], e[:, 0], n))
    du, dv = ca.mtimes(De, u), ca.mtimes(De, v)
    l2 = du * du + dv * dv
    w = ca.DM(problem.edge_weights)
    r = ca.DM(problem.lengths_3d) - ca.sqrt(l2)
    obj = ca.sum1(w * r * r)

    g, lbg, ubg = [], [], []
    n_angle = 0
    if angle_sums and len(problem.interior):
        ang = []
        for k in range(3):
            Da = to_casadi(_selector(f[:, (k + 1) % 3], f[:, k], n))
            Db = to_casadi(_selector(f[:, (k + 2) % 3], f[:, k], n))
            au, av = ca.mtimes(Da, u), ca.mtimes(Da, v)
            bu, bv = ca.mtimes(Db, u), ca.mtimes(Db, v)
            ang.append(ca.atan2(au * bv - av * bu, au * bu + av * bv))
        theta = ca.vertcat(*ang)                               # corner k of face t at k*m + t
        m = len(f)
        corner_vertex = np.concatenate([f[:, k] for k in range(3)])
        row_of = -np.ones(n, dtype=np.int64)
        row_of[problem.interior] = np.arange(len(problem.interior))
        keep = row_of[corner_vertex] >= 0
        S = sp.csr_matrix((np.ones(int(keep.sum())), (row_of[corner_vertex[keep]], np.nonzero(keep)[0])),
                          shape=(len(problem.interior), 3 * m))
        g.append(ca.mtimes(to_casadi(S), theta))
        n_angle = len(problem.interior)
        lbg.append(np.full(n_angle, 2 * np.pi))
        ubg.append(np.full(n_angle, 2 * np.pi))

    g.append(l2)
    lbg.append((length_margin * problem.lengths_3d) ** 2)
    ubg.append(np.full(len(e), np.inf))

    D1 = to_casadi(_selector(f[:, 1], f[:, 0], n))
    D2 = to_casadi(_selector(f[:, 2], f[:, 0], n))
    e1u, e1v = ca.mtimes(D1, u), ca.mtimes(D1, v)
    e2u, e2v = ca.mtimes(D2, u), ca.mtimes(D2, v)
    g.append(0.5 * (e1u * e2v - e1v * e2u))
    lbg.append(area_margin * problem.areas_3d)
    ubg.append(np.full(len(f), np.inf))

    pin = int(problem.boundary[0][0])
    nb = np.unique(e[(e[:, 0] == pin) | (e[:, 1] == pin)])
    nb = nb[nb != pin]
    d = uv_start[nb] - uv_start[pin]
    q = int(nb[np.argmax(np.abs(d[:, 0]) - np.abs(d[:, 1]))])   # an edge mostly along u: fixing v_q kills rotation
    lbx = np.full(2 * n, -np.inf)
    ubx = np.full(2 * n, np.inf)
    for idx, val in ((pin, uv_start[pin, 0]), (n + pin, uv_start[pin, 1]), (n + q, uv_start[q, 1])):
        lbx[idx] = ubx[idx] = val
    return FlattenNlp(x=x, f=obj, g=ca.vertcat(*g), lbg=np.concatenate(lbg), ubg=np.concatenate(ubg),
                      lbx=lbx, ubx=ubx, n_angle=n_angle, n_length=len(e), n_area=len(f))


def _pick(idx: np.ndarray, n: int) -> sp.csr_matrix:
    """Rows x[idx] as a sparse (len, n) selection matrix."""
    return sp.csr_matrix((np.ones(len(idx)), (np.arange(len(idx)), idx)), shape=(len(idx), n))


def build_nlp_lengths(problem: FlattenProblem, *, length_margin: float = 1e-3,
                      triangle_margin: float = 1e-4) -> FlattenNlp:
    """The edge-length NLP (see the module docstring); ``g`` = [angle sums; triangle inequalities]."""
    import casadi as ca

    from formulations.flatten.topology import unique_edges

    if problem.cost is not None:
        raise Unsupported("the flatten NLP encodes the EBF energy only; a custom cost callable "
                          "cannot be written as a CasADi expression (use a heuristic solver)")
    f, n_e = problem.faces, len(problem.edges)
    _, fe = unique_edges(f)
    # MX graph with one scalar corner-angle function mapped over all 3m corners: CasADi derives the
    # Jacobian/Hessian sparsity from the scalar function, so building scales to 50k-face meshes
    # (a flat SX graph of the same model takes ~10x longer to hand to IPOPT)
    x = ca.MX.sym("l", n_e)
    L = problem.lengths_3d
    obj = ca.sumsqr(ca.DM(np.sqrt(problem.edge_weights)) * (ca.DM(L) - x))
    m = len(f)
    # corner k of face t: adjacent edges fe[t, k] (k -> k+1) and fe[t, k+2] (k+2 -> k), opposite fe[t, k+1]
    adj1 = np.concatenate([fe[:, k] for k in range(3)])
    adj2 = np.concatenate([fe[:, (k + 2) % 3] for k in range(3)])
    opp = np.concatenate([fe[:, (k + 1) % 3] for k in range(3)])
    sa, sb, sc = ca.SX.sym("a"), ca.SX.sym("b"), ca.SX.sym("c")
    corner = ca.Function("corner_angle", [sa, sb, sc], [ca.acos((sa * sa + sb * sb - sc * sc) / (2 * sa * sb))])
    theta = corner.map(3 * m)(x[adj1.tolist()].T, x[adj2.tolist()].T, x[opp.tolist()].T).T
    corner_vertex = np.concatenate([f[:, k] for k in range(3)])
    row_of = -np.ones(problem.n, dtype=np.int64)
    row_of[problem.interior] = np.arange(len(problem.interior))
    keep = row_of[corner_vertex] >= 0
    S = sp.csr_matrix((np.ones(int(keep.sum())), (row_of[corner_vertex[keep]], np.nonzero(keep)[0])),
                      shape=(len(problem.interior), 3 * m))
    g_angle = ca.mtimes(to_casadi(S), theta)
    # triangle inequalities l_a + l_b - l_c >= margin * perimeter (3D), linear
    per = L[fe].sum(axis=1)
    T = sp.csr_matrix((np.ones(3 * m), (np.arange(3 * m), adj1)), shape=(3 * m, n_e)) \
        + sp.csr_matrix((np.ones(3 * m), (np.arange(3 * m), adj2)), shape=(3 * m, n_e)) \
        - sp.csr_matrix((np.ones(3 * m), (np.arange(3 * m), opp)), shape=(3 * m, n_e))
    g_tri = ca.mtimes(to_casadi(T), x)
    n_angle = len(problem.interior)
    return FlattenNlp(x=x, f=obj, g=ca.vertcat(g_angle, g_tri),
                      lbg=np.r_[np.full(n_angle, 2 * np.pi), triangle_margin * np.tile(per, 3)],
                      ubg=np.r_[np.full(n_angle, 2 * np.pi), np.full(3 * m, np.inf)],
                      lbx=length_margin * L, ubx=np.full(n_e, np.inf),
                      n_angle=n_angle, n_length=n_e, n_area=3 * m)
