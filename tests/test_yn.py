"""Yoshikawa-Nagai method held to the paper (section II-B, section III example, Fig. 5) and to
docs/design.md, section 5.4. Forces [N] and positions [m] are in the object frame throughout."""

from __future__ import annotations

import numpy as np
import pytest

from ifdt_cli.errors import MethodError
from ifdt_cli.grasp import grasp_matrix, null_space_basis
from ifdt_cli.layout import load_layout
from ifdt_cli.methods import Decomposition, decompose
from ifdt_cli.methods.yn import YoshikawaNagai, grasp_geometry, pair_order

SQRT3 = np.sqrt(3.0)
# Paper section III, Fig. 4: three contacts on a circle of radius 2, normals pointing inward.
PAPER_R = np.array([[0.0, -2.0], [SQRT3, 1.0], [-SQRT3, 1.0]])
PAPER_NORMALS = -PAPER_R / np.linalg.norm(PAPER_R, axis=1, keepdims=True)
PAPER_MU = 0.9
# A tetrahedron of contacts on a sphere: 4 non-coplanar contacts in space.
TETRA_R = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]]) * 0.03
# Comparison tolerance [N] for quantities of order 1 N computed through a few linear solves.
ATOL = 1e-10


def paper_forces(eps: np.ndarray | float) -> np.ndarray:
    """f1 = [1, 2], f2 = [-eps, -1], f3 = [eps, -1] (paper section III), shape (S, 3, 2)."""
    eps = np.atleast_1d(np.asarray(eps, dtype=float))
    ones = np.ones_like(eps)
    return np.stack([np.stack([ones, 2 * ones], 1), np.stack([-eps, -ones], 1),
                     np.stack([eps, -ones], 1)], axis=1)


def paper_yn(eps: np.ndarray | float) -> Decomposition:
    return decompose(paper_forces(eps), PAPER_R, method="yn", mu=PAPER_MU, normals=PAPER_NORMALS)


def squeeze_columns(positions: np.ndarray) -> np.ndarray:
    """B_c at alpha = +1 built independently of the module: (N*d, P) in the documented order."""
    n, d = positions.shape
    pairs = pair_order(n)
    columns = np.zeros((n, d, len(pairs)))
    for p, (i, j) in enumerate(pairs):
        e = (positions[j] - positions[i]) / np.linalg.norm(positions[j] - positions[i])
        columns[i, :, p] = e
        columns[j, :, p] = -e
    return columns.reshape(n * d, len(pairs))


def assert_yn_conditions(dec: Decomposition, positions: np.ndarray) -> None:
    """Every ok sample satisfies the paper's conditions, re-derived from f_c, f_m and the
    diagnostics: W f_c = 0 (eq. 3), f = f_c + f_m (eq. 1), f_c = B_c h with h >= 0 for the
    reported grasp mode, no MF along the line of a pair at its selected contact, and no MF
    against the pair's CF direction at either contact."""
    n, d = positions.shape
    pairs = pair_order(n)
    w = grasp_matrix(positions)
    b1 = squeeze_columns(positions)
    for s in np.flatnonzero(dec.status == "ok"):
        fc, fm, f = dec.compensating[s], dec.manipulating[s], dec.forces[s]
        scale = max(np.abs(f).max(), 1.0)
        np.testing.assert_allclose(w @ fc.ravel(), 0.0, atol=ATOL * scale / np.abs(positions).max())
        np.testing.assert_allclose(fc + fm, f, atol=ATOL * scale)
        alpha = np.array([1.0 if c == "+" else -1.0 for c in dec.diagnostics["yn_grasp_mode"][s]])
        selected = [int(c) - 1 for c in dec.diagnostics["yn_selection"][s]]
        g, *_ = np.linalg.lstsq(b1, fc.ravel(), rcond=None)
        np.testing.assert_allclose(b1 @ g, fc.ravel(), atol=ATOL * scale)
        assert np.all(alpha * g >= -ATOL * scale), "h = alpha g must be >= 0"
        for p, (i, j) in enumerate(pairs):
            e = b1[i * d:(i + 1) * d, p]
            assert selected[p] in (i, j)
            assert abs(e @ fm[selected[p]]) <= ATOL * scale
            assert alpha[p] * (e @ fm[i]) >= -ATOL * scale
            assert -alpha[p] * (e @ fm[j]) >= -ATOL * scale
        assert dec.diagnostics["yn_feasible"][s] >= 1


def random_forces(positions: np.ndarray, count: int, seed: int) -> np.ndarray:
    """Random forces around a squeeze towards the centroid, so that many samples have a YN
    decomposition and many do not. Shape (count, N, d) [N]."""
    rng = np.random.default_rng(seed)
    inward = positions.mean(axis=0) - positions
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    return 2.0 * inward + rng.normal(size=(count, *positions.shape))


# --- the paper's example (section III, Figs. 4-5) ------------------------------------------------

def test_pair_order_puts_the_edge_opposite_contact_p_at_p():
    # Fig. 5: alpha = [- + +] stretches the CF between r_2 and r_3, so pair 1 is (2, 3).
    assert pair_order(3) == ((1, 2), (0, 2), (0, 1))
    assert pair_order(4) == ((2, 3), (1, 3), (1, 2), (0, 3), (0, 2), (0, 1))
    assert pair_order(2) == ((0, 1),)


def test_paper_example_grasp_modes():
    geometry = grasp_geometry(PAPER_R, PAPER_NORMALS, PAPER_MU)
    # Geometry alone (friction cones, mu = 0.9) admits "all squeeze" and each single stretch:
    # the triangle and its normals are symmetric under 120-degree rotations, which map "-++"
    # onto "+-+" and "++-". Two stretches would pull one contact outward from both sides.
    assert set(geometry.mode_names) == {"+++", "-++", "+-+", "++-"}
    # The modes that actually carry a solution over eps are exactly the two of Fig. 5.
    eps = np.linspace(-3.0, 3.0, 6001)
    dec = paper_yn(eps)
    ok = dec.status == "ok"
    assert set(dec.diagnostics["yn_grasp_mode"][ok]) == {"-++", "+++"}
    assert np.all(dec.diagnostics["yn_feasible"] <= 1)


def test_paper_example_chosen_mode_switches_from_stretch_to_squeeze():
    small, large = [-1.0, -0.2, 0.0, 0.1, 0.3, 0.35], [0.6, 0.8, 1.0, 2.0]
    dec_small, dec_large = paper_yn(small), paper_yn(large)
    assert list(dec_small.status) == ["ok"] * len(small)
    assert list(dec_large.status) == ["ok"] * len(large)
    assert set(dec_small.diagnostics["yn_grasp_mode"]) == {"-++"}
    assert set(dec_large.diagnostics["yn_grasp_mode"]) == {"+++"}
    # selected contacts per pair (2,3), (1,3), (1,2)
    assert set(dec_small.diagnostics["yn_selection"]) == {"312"}
    assert set(dec_large.diagnostics["yn_selection"]) == {"212"}
    assert_yn_conditions(dec_small, PAPER_R)
    assert_yn_conditions(dec_large, PAPER_R)


def has_solution(eps: float) -> bool:
    return bool(paper_yn(eps).status[0] == "ok")


def interval_end(solved: float, unsolved: float) -> float:
    """Bisection to 1e-13 between an eps with a YN solution and one without."""
    for _ in range(60):
        middle = 0.5 * (solved + unsolved)
        if has_solution(middle):
            solved = middle
        else:
            unsolved = middle
    return 0.5 * (solved + unsolved)


def test_paper_empty_interval_ends_match_the_paper():
    lower = interval_end(0.30, 0.45)
    upper = interval_end(0.65, 0.45)
    # Paper section III: "for eps in [0.356; 0.577] there exists no solution". The reconstruction
    # gives the open interval (1/sqrt3 - 2/9, 1/sqrt3) = (0.355128..., 0.577350...): at the lower
    # end h of the stretching pair (2, 3) of mode "-++" reaches 0, at the upper end h of the same
    # pair in mode "+++". The paper's ends are its first and last 3-decimal eps without a solution.
    # (the sign tests accept 1e-9 |f| of rounding, which moves the ends by less than 1e-8)
    assert lower == pytest.approx(1 / SQRT3 - 2 / 9, abs=1e-8)
    assert upper == pytest.approx(1 / SQRT3, abs=1e-8)
    assert np.ceil(lower * 1000) / 1000 == pytest.approx(0.356)
    assert np.floor(upper * 1000) / 1000 == pytest.approx(0.577)
    # just inside is empty, just outside is not
    inside = paper_yn([lower + 1e-6, upper - 1e-6])
    outside = paper_yn([lower - 1e-6, upper + 1e-6])
    assert list(inside.status) == ["empty", "empty"]
    assert list(outside.status) == ["ok", "ok"]
    assert list(outside.diagnostics["yn_grasp_mode"]) == ["-++", "+++"]


def test_paper_empty_interval_on_a_three_decimal_grid():
    eps = np.round(np.arange(300, 651) / 1000, 3)
    dec = paper_yn(eps)
    empty = eps[dec.status == "empty"]
    assert empty.min() == pytest.approx(0.356)
    assert empty.max() == pytest.approx(0.577)
    assert empty.size == 577 - 356 + 1
    assert list(paper_yn([0.355, 0.356, 0.577, 0.578]).status) == ["ok", "empty", "empty", "ok"]
    empty_rows = dec.status == "empty"
    assert set(dec.diagnostics["yn_grasp_mode"][empty_rows]) == {None}
    assert set(dec.diagnostics["yn_selection"][empty_rows]) == {None}
    assert set(dec.diagnostics["yn_feasible"][empty_rows]) == {0}
    assert np.all(np.isnan(dec.compensating[empty_rows]))


def test_paper_example_at_eps_zero():
    # Hand-derived from the selection "312": f_m3 has no x part (pair (2,3) selects 3), f_m1 is
    # normal to e_13 and f_m2 normal to e_12, and sum f_m, sum r x f_m equal those of f (eq. 2):
    # f_m1 = 5/(3 sqrt3) [sqrt3/2, 1/2], f_m2 = 1/(3 sqrt3) [sqrt3/2, -1/2], f_m3 = [0, -2/(3 sqrt3)].
    dec = paper_yn(0.0)
    assert dec.status[0] == "ok"
    expected = np.array([[5 / 6, 5 / (6 * SQRT3)], [1 / 6, -1 / (6 * SQRT3)], [0.0, -2 / (3 * SQRT3)]])
    np.testing.assert_allclose(dec.manipulating[0], expected, atol=ATOL)
    assert dec.bound_violation[0] <= 0          # no virtual forces (eq. 6)
    assert_yn_conditions(dec, PAPER_R)


# --- two fingers: eq. (7) ------------------------------------------------------------------------

@pytest.mark.parametrize("dims", [2, 3])
def test_two_fingers_reproduce_eq7(dims):
    rng = np.random.default_rng(7 + dims)
    for _ in range(20):
        r = rng.normal(size=(2, dims))
        forces = rng.normal(size=(200, 2, dims))
        yn = decompose(forces, r, method="yn", mu=0.5)
        two = decompose(forces, r, method="two-finger")
        e12 = (r[1] - r[0]) / np.linalg.norm(r[1] - r[0])
        k1, k2 = forces[:, 0] @ e12, -(forces[:, 1] @ e12)
        squeezing = (k1 > 0) & (k2 > 0)
        # Where eq. (7) squeezes, YN (inward normals along the line: squeeze admissible) agrees.
        assert np.all(yn.status[squeezing] == "ok")
        np.testing.assert_allclose(yn.compensating[squeezing], two.compensating[squeezing], atol=ATOL)
        assert set(yn.diagnostics["yn_grasp_mode"][squeezing]) == {"+"}
        # Stretching points the CF out of the object, never inside a friction cone; Table I's
        # alpha = 0 (projections of opposite signs) has no feasible selection: both are empty.
        assert np.all(yn.status[~squeezing] == "empty")
        assert_yn_conditions(yn, r)


def test_two_fingers_stretching_where_the_normals_allow_it():
    # Fingers spreading inside a hole: the surface normals point away from each other, so only
    # the stretching mode is admissible and eq. (7) with alpha < 0 is reproduced.
    rng = np.random.default_rng(3)
    r = np.array([[0.0, 0.0, 0.0], [0.02, 0.01, -0.01]])
    e12 = (r[1] - r[0]) / np.linalg.norm(r[1] - r[0])
    normals = np.array([-e12, e12])
    assert grasp_geometry(r, normals, 0.3).mode_names == ["-"]
    forces = rng.normal(size=(500, 2, 3))
    yn = decompose(forces, r, method="yn", mu=0.3, normals=normals)
    two = decompose(forces, r, method="two-finger")
    k1, k2 = forces[:, 0] @ e12, -(forces[:, 1] @ e12)
    stretching = (k1 < 0) & (k2 < 0)
    assert np.all(yn.status[stretching] == "ok") and np.all(yn.status[~stretching] == "empty")
    np.testing.assert_allclose(yn.compensating[stretching], two.compensating[stretching], atol=ATOL)


# --- where YN exists -----------------------------------------------------------------------------

def test_coplanar_four_contacts_in_space_are_empty():
    # The paper's human-human layout (Fig. 9): YN gives the empty set for every sample.
    layout = load_layout("dyad-120-60-120-60")
    r = layout.contact_positions
    # The 6 pair vectors lie in the plane of the contacts and span only the 5 in-plane internal
    # forces; the null space of W has dimension 6 (one internal force normal to the plane).
    assert np.linalg.matrix_rank(squeeze_columns(r), tol=1e-9) == 5
    assert null_space_basis(r).shape[1] == 6
    geometry = grasp_geometry(r, layout.inward_normals, layout.friction_coefficient)
    assert not geometry.exists and "rank 5" in geometry.reason
    dec = decompose(random_forces(r, 100, seed=1), r, method="yn",
                    mu=layout.friction_coefficient, normals=layout.inward_normals)
    assert set(dec.status) == {"empty"}
    assert set(dec.diagnostics["yn_grasp_mode"]) == {None}
    assert set(dec.diagnostics["yn_feasible"]) == {0}


@pytest.mark.parametrize("positions", [
    np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]),           # 4 in the plane
    np.vstack([TETRA_R, [[0.0, 0.0, 0.05]]]),                               # 5 in space
    np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]),                         # collinear, plane
    np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [3.0, 3.0, 3.0]]),          # collinear, space
], ids=["4-in-2d", "5-in-3d", "collinear-2d", "collinear-3d"])
def test_layouts_without_a_decomposition_are_empty_not_errors(positions):
    assert not grasp_geometry(positions).exists
    dec = decompose(random_forces(positions, 20, seed=2), positions, method="yn")
    assert set(dec.status) == {"empty"}


@pytest.mark.parametrize("positions, normals", [
    (PAPER_R, PAPER_NORMALS),
    (load_layout("tripod-120").contact_positions, load_layout("tripod-120").inward_normals),
    (TETRA_R, None),
    (np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.01], [0.0, 0.04, -0.01]]), None),
], ids=["paper-2d", "tripod-3d", "tetrahedron", "triangle-3d"])
def test_ok_results_satisfy_the_yn_conditions(positions, normals):
    dec = decompose(random_forces(positions, 400, seed=4), positions, method="yn", normals=normals)
    ok = dec.status == "ok"
    assert 0 < ok.sum() < ok.size
    assert_yn_conditions(dec, positions)


def test_planar_tripod_in_space_has_the_planar_grasp_modes():
    layout = load_layout("tripod-120")
    r, normals = layout.contact_positions, layout.inward_normals
    space = grasp_geometry(r, normals, 0.9)
    plane = grasp_geometry(r[:, :2], normals[:, :2], 0.9)
    assert sorted(space.mode_names) == sorted(plane.mode_names) == ["+++", "++-", "+-+", "-++"]
    # Without friction the CFs must lie along the normals: only "all squeeze" remains, exactly.
    assert grasp_geometry(r, normals, 0.0).mode_names == ["+++"]
    assert grasp_geometry(r[:, :2], normals[:, :2], 0.0).mode_names == ["+++"]


@pytest.mark.parametrize("margin, admissible", [(-1e-4, True), (1e-4, False)])
def test_friction_cone_threshold_in_space(margin, admissible):
    # Two contacts, normals tilted off the line by theta: squeezing is admissible iff
    # tan(theta) <= mu. The tilts go in two different directions, so the tangential part of the
    # CF falls between the facets of the polyhedral cones and the bracket has to decide.
    mu = 0.7
    theta = np.arctan(mu) + margin
    r = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]])
    n1 = np.array([np.cos(theta), np.sin(theta) * np.cos(0.3), np.sin(theta) * np.sin(0.3)])
    n2 = np.array([-np.cos(theta), np.sin(theta) * np.cos(1.1), np.sin(theta) * np.sin(1.1)])
    modes = grasp_geometry(r, np.array([n1, n2]), mu).mode_names
    assert modes == (["+"] if admissible else [])


# --- batching, options and invariance ------------------------------------------------------------

def test_batched_results_equal_one_sample_at_a_time():
    forces = random_forces(TETRA_R, 60, seed=5)
    batch = decompose(forces, TETRA_R, method="yn", mu=0.8)
    assert 0 < np.sum(batch.status == "ok") < 60
    for s in range(forces.shape[0]):
        single = decompose(forces[s], TETRA_R, method="yn", mu=0.8)
        assert single.status[0] == batch.status[s]
        np.testing.assert_allclose(single.compensating[0], batch.compensating[s], atol=1e-12)
        for key in ("yn_grasp_mode", "yn_selection", "yn_feasible"):
            assert single.diagnostics[key][0] == batch.diagnostics[key][s]


def test_default_normals_point_at_the_centroid():
    forces = random_forces(TETRA_R, 100, seed=6)
    towards_centroid = TETRA_R.mean(axis=0) - TETRA_R
    towards_centroid /= np.linalg.norm(towards_centroid, axis=1, keepdims=True)
    default = decompose(forces, TETRA_R, method="yn")
    explicit = decompose(forces, TETRA_R, method="yn", normals=3.0 * towards_centroid)
    assert list(default.status) == list(explicit.status)
    np.testing.assert_array_equal(default.compensating, explicit.compensating)


def test_invariant_to_a_shift_and_scale_of_the_frame():
    forces = random_forces(TETRA_R, 100, seed=8)
    base = decompose(forces, TETRA_R, method="yn")
    moved = decompose(forces, 40.0 * TETRA_R + [1.0, -2.0, 0.5], method="yn")
    assert list(base.status) == list(moved.status)
    np.testing.assert_allclose(base.compensating, moved.compensating, atol=1e-11)
    assert list(base.diagnostics["yn_grasp_mode"]) == list(moved.diagnostics["yn_grasp_mode"])


def test_zero_and_missing_samples():
    forces = paper_forces([0.0, 0.0, 0.0])
    forces[1] = 0.0
    forces[2, 0, 0] = np.nan
    dec = decompose(forces, PAPER_R, method="yn", mu=PAPER_MU, normals=PAPER_NORMALS)
    assert list(dec.status) == ["ok", "ok", "missing"]
    np.testing.assert_array_equal(dec.compensating[1], 0.0)
    assert dec.diagnostics["yn_feasible"][2] == 0 and dec.diagnostics["yn_grasp_mode"][2] is None


def test_bad_options_are_method_errors():
    forces = paper_forces(0.0)
    with pytest.raises(MethodError, match="normals"):
        decompose(forces, PAPER_R, method="yn", normals=np.ones((2, 2)))
    with pytest.raises(MethodError, match="zero"):
        decompose(forces, PAPER_R, method="yn", normals=np.zeros((3, 2)))
    with pytest.raises(MethodError, match="friction"):
        decompose(forces, PAPER_R, method="yn", mu=-0.1)


def test_layout_options_give_normals_and_friction():
    layout = load_layout("tripod-120")
    options = YoshikawaNagai().layout_options(layout)
    assert options["mu"] == layout.friction_coefficient
    np.testing.assert_array_equal(options["normals"], layout.inward_normals)
