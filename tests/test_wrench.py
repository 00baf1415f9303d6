"""IFDT and VL for contacts that transmit torques: the wrench problem's constraints, invariances,
the point-contact case, and an independent multi-start solve of the same problem."""

import numpy as np
import pytest
from scipy.linalg import null_space
from scipy.optimize import minimize

from ifdt_cli.contacts import Contacts
from ifdt_cli.errors import MethodError
from ifdt_cli.grasp import wrench_null_space_basis
from ifdt_cli.layout import load_layout
from ifdt_cli.methods import decompose
from ifdt_cli.solvers.engine import solve_ifdt
from ifdt_cli.solvers.problem import CERTIFIED_GAP

MODELS = ("point", "soft_finger", "wrench")


def random_case(rng, n, models, dims=3, samples=1, scale=1.0):
    """Positions (N, dims) [m], unit normals (N, 3), forces (S, N, dims) [N], torques (S, N, 3)."""
    r = rng.normal(size=(n, dims)) * 0.05 * scale
    normals = rng.normal(size=(n, 3))
    if dims == 2:
        normals[:, 2] = 0.0
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    f = rng.normal(size=(samples, n, dims)) * 5.0
    tau = rng.normal(size=(samples, n, 3)) * 0.2 * scale
    contacts = Contacts(models=tuple(models), normals=normals, length_m=0.05 * scale, dims=dims)
    return r, contacts, f, tau


def cases(seed=0, count=40):
    rng = np.random.default_rng(seed)
    for k in range(count):
        n = 2 + k % 3
        models = [MODELS[(k + i * (k // 3 + 1)) % 3] for i in range(n)]
        if "point" not in models or k % 2:       # every model in every position, and pure layouts
            models[0] = MODELS[k % 3]
        if all(m == "point" for m in models):
            models[-1] = "wrench"
        yield random_case(rng, n, models, samples=4)


def object_wrench(r, f, tau):
    """(sum f_i, sum r_i x f_i + tau_i) per sample [N, N m]: from the definition."""
    return np.concatenate([f.sum(axis=1), (np.cross(r, f) + tau).sum(axis=1)], axis=1)


def test_compensating_wrenches_cancel_and_respect_the_bound_in_the_metric():
    for r, contacts, f, tau in cases():
        d = decompose(f, r, "ifdt", torques=tau, contacts=contacts)
        assert np.all(d.status == "ok") and np.all(d.diagnostics["certified"])
        L = contacts.length_m
        resultant = object_wrench(r, d.compensating, d.compensating_torques)
        assert np.abs(resultant).max() < 1e-9 * max(np.abs(f).max(), 1.0)
        for k, model in enumerate(contacts.models):
            tc = d.compensating_torques[:, k]
            if model == "point":
                assert np.all(tc == 0.0)
            if model == "soft_finger":      # only along the normal
                assert np.abs(np.cross(tc, contacts.normals[k])).max() < 1e-9
        # every bounding constraint: |w_c,i|^2 <= <w_i, w_c,i> in the metric
        square = np.sum(d.compensating**2, axis=2) + np.sum(d.compensating_torques**2, axis=2) / L**2
        work = np.sum(d.forces * d.compensating, axis=2) + np.sum(d.torques * d.compensating_torques, axis=2) / L**2
        assert np.all(square <= work + 1e-9 * np.max(square))
        assert np.nanmax(d.bound_violation) <= 1e-9 * np.nanmax(d.objective)
        assert np.allclose(d.objective, square.sum(axis=1), rtol=1e-12)


def test_point_contacts_give_the_force_only_results_bit_for_bit():
    layout = load_layout("dyad-120-60-120-60")
    rng = np.random.default_rng(3)
    f = rng.normal(size=(300, 4, 3)) * 3.0
    tau = rng.normal(size=(300, 4, 3))
    contacts = layout.contacts()
    assert contacts.point_only
    for method in ("ifdt", "vl"):
        plain = decompose(f, layout.contact_positions, method)
        given = decompose(f, layout.contact_positions, method, torques=tau, contacts=contacts)
        for name in ("compensating", "manipulating", "objective", "bound_violation"):
            assert np.array_equal(getattr(plain, name), getattr(given, name), equal_nan=True)
        assert given.torques is None


def test_the_wrench_basis_of_point_contacts_gives_the_force_problems_optimum():
    # the generalised path, forced onto point contacts (D = 6, zero torque rows), finds the
    # optimum of the force problem's own path
    layout = load_layout("tripod-120")
    rng = np.random.default_rng(4)
    f = rng.normal(size=(50, 3, 3)) * 2.0
    r = layout.contact_positions
    contacts = Contacts(models=("point",) * 3, normals=layout.contacts().normals, length_m=0.025)
    basis = wrench_null_space_basis(r, contacts.models, contacts.normals, contacts.length_m)
    restart = np.ones(50, dtype=bool)
    wide = solve_ifdt(contacts.metric(f, np.zeros((50, 3, 3))), r, restart, basis=basis)
    plain = solve_ifdt(f, r, restart)
    assert np.all(wide.compensating[..., 3:] == 0.0)
    assert np.allclose(wide.compensating[..., :3], plain.compensating, atol=1e-9)
    assert np.all(wide.diagnostics["certified"])


def test_shifting_the_object_frame_changes_nothing():
    for r, contacts, f, tau in list(cases(seed=5, count=12)):
        base = decompose(f, r, "ifdt", torques=tau, contacts=contacts)
        moved = decompose(f, r + np.array([0.3, -1.2, 0.7]), "ifdt", torques=tau, contacts=contacts)
        vl = decompose(f, r, "vl", torques=tau, contacts=contacts)
        vl_moved = decompose(f, r + np.array([0.3, -1.2, 0.7]), "vl", torques=tau, contacts=contacts)
        for a, b in ((base, moved), (vl, vl_moved)):
            assert np.allclose(a.compensating, b.compensating, atol=1e-8)
            assert np.allclose(a.compensating_torques, b.compensating_torques, atol=1e-9)


def test_a_change_of_length_unit_scales_the_torques_only():
    k = 1000.0      # metres to millimetres
    for r, contacts, f, tau in list(cases(seed=6, count=12)):
        metres = decompose(f, r, "ifdt", torques=tau, contacts=contacts)
        scaled = Contacts(contacts.models, contacts.normals, contacts.length_m * k, contacts.dims)
        millimetres = decompose(f, r * k, "ifdt", torques=tau * k, contacts=scaled)
        assert np.allclose(millimetres.compensating, metres.compensating, atol=1e-8)
        assert np.allclose(millimetres.compensating_torques, metres.compensating_torques * k, atol=1e-8 * k)
        assert np.allclose(millimetres.manipulating_torques, metres.manipulating_torques * k, atol=1e-8 * k)
        assert np.allclose(millimetres.objective, metres.objective, rtol=1e-9)


def multistart_optimum(r, contacts, f, tau, starts=12, seed=0):
    """The best of SLSQP solves of the wrench problem from random starts, stated in newtons
    and newton-metres from its definition (not through the package's basis)."""
    n = r.shape[0]
    L = contacts.length_m
    normals = contacts.normals
    transmitted = contacts.transmitted(tau[None])[0]

    def split(x):
        return x[: 3 * n].reshape(n, 3), x[3 * n:].reshape(n, 3)

    def objective(x):
        fc, tc = split(x)
        return -(np.sum(fc**2) + np.sum(tc**2) / L**2)

    def equalities(x):
        fc, tc = split(x)
        rows = [fc.sum(axis=0), (np.cross(r, fc) + tc).sum(axis=0)]
        for k, model in enumerate(contacts.models):
            if model == "point":
                rows.append(tc[k])
            elif model == "soft_finger":
                rows.append(np.cross(tc[k], normals[k]))
        return np.concatenate(rows)

    def bounds(x):
        fc, tc = split(x)
        return (np.sum(f * fc, axis=1) + np.sum(transmitted * tc, axis=1) / L**2
                - np.sum(fc**2, axis=1) - np.sum(tc**2, axis=1) / L**2)

    def objective_gradient(x):
        fc, tc = split(x)
        return -2 * np.concatenate([fc.ravel(), tc.ravel() / L**2])

    def bounds_jacobian(x):
        fc, tc = split(x)
        rows = np.zeros((n, 6 * n))
        for k in range(n):
            rows[k, 3 * k: 3 * k + 3] = f[k] - 2 * fc[k]
            rows[k, 3 * n + 3 * k: 3 * n + 3 * k + 3] = (transmitted[k] - 2 * tc[k]) / L**2
        return rows

    # the equalities are linear: solved over their null space x = N z (from an SVD of their
    # exact Jacobian), with exact gradients; SLSQP's own finite differences cost 20x the time
    unit = np.eye(6 * n)
    jacobian = np.stack([equalities(e) for e in unit], axis=1) - equalities(np.zeros(6 * n))[:, None]
    free = null_space(jacobian)
    rng = np.random.default_rng(seed)
    best = 0.0
    for _ in range(starts):
        x0 = np.concatenate([(f * rng.uniform(0, 1, (n, 1))).ravel(),
                             (transmitted * rng.uniform(0, 1, (n, 1))).ravel()])
        x0 += rng.normal(size=x0.size) * 0.3 * np.abs(x0).max()
        res = minimize(lambda z: objective(free @ z), free.T @ x0, jac=lambda z: free.T @ objective_gradient(free @ z),
                       method="SLSQP", constraints=[{"type": "ineq", "fun": lambda z: bounds(free @ z),
                                                     "jac": lambda z: bounds_jacobian(free @ z) @ free}],
                       options={"maxiter": 500, "ftol": 1e-12})
        x = free @ res.x
        if (np.abs(equalities(x)).max() < 1e-7 and bounds(x).min() > -1e-7):
            best = max(best, -objective(x))
    return best


@pytest.mark.parametrize("seed", range(3))
def test_never_below_an_independent_multistart_solve_never_certified_above_it(seed):
    rng = np.random.default_rng(100 + seed)
    for k in range(9):
        n = 2 + k % 3
        models = [MODELS[(k // 3 + i) % 3] for i in range(n)]
        if all(m == "point" for m in models):
            models[0] = "soft_finger"
        r, contacts, f, tau = random_case(rng, n, models)
        d = decompose(f, r, "ifdt", torques=tau, contacts=contacts)
        reference = multistart_optimum(r, contacts, f[0], tau[0], seed=k)
        value, bound = float(d.objective[0]), float(d.diagnostics["upper_bound"][0])
        assert value >= reference * (1 - 1e-6) - 1e-9, (models, value, reference)
        assert bound >= reference * (1 - 1e-6) - 1e-9
        if d.diagnostics["certified"][0]:
            assert (bound - value) <= CERTIFIED_GAP * bound + 1e-12


def test_vl_is_the_metric_weighted_pseudo_inverse():
    for r, contacts, f, tau in list(cases(seed=8, count=9)):
        d = decompose(f, r, "vl", torques=tau, contacts=contacts)
        L = contacts.length_m
        # the wrenches the contacts can transmit, as columns in newtons and newton-metres
        columns = []
        for k, model in enumerate(contacts.models):
            axes = {"point": np.zeros((3, 0)), "soft_finger": contacts.normals[k][:, None],
                    "wrench": np.eye(3)}[model]
            block = np.zeros((6 * len(r), 3 + axes.shape[1]))
            block[6 * k: 6 * k + 3, :3] = np.eye(3)
            block[6 * k + 3: 6 * k + 6, 3:] = axes
            columns.append(block)
        basis = np.hstack(columns)
        grasp = np.zeros((6, 6 * len(r)))
        for k, p in enumerate(r):
            grasp[:3, 6 * k: 6 * k + 3] = np.eye(3)
            grasp[3:, 6 * k: 6 * k + 3] = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
            grasp[3:, 6 * k + 3: 6 * k + 6] = np.eye(3)
        metric = np.diag(np.tile([1, 1, 1, L**-2, L**-2, L**-2], len(r)))
        g = basis.T @ metric @ basis                    # the metric on the free coordinates
        w = grasp @ basis
        inverse = np.linalg.inv(g)
        projector = inverse @ w.T @ np.linalg.pinv(w @ inverse @ w.T) @ w
        wrench = np.concatenate([f, d.torques], axis=2).reshape(f.shape[0], -1)
        free = wrench @ np.linalg.pinv(basis).T
        manipulating = (free @ projector.T) @ basis.T
        expected = manipulating.reshape(f.shape[0], len(r), 6)
        assert np.allclose(d.manipulating, expected[..., :3], atol=1e-9)
        assert np.allclose(d.manipulating_torques, expected[..., 3:], atol=1e-9)


def test_planar_wrench_contacts_transmit_a_moment_about_z_only():
    rng = np.random.default_rng(9)
    r, contacts, f, tau = random_case(rng, 3, ("wrench", "point", "soft_finger"), dims=2, samples=20)
    d = decompose(f, r, "ifdt", torques=tau, contacts=contacts)
    assert np.all(d.diagnostics["certified"])
    assert np.all(d.torques[..., :2] == 0.0) and np.all(d.torques[:, 1:] == 0.0)
    assert np.all(d.compensating_torques[:, 1:] == 0.0)
    f3 = np.concatenate([d.compensating, np.zeros(d.compensating.shape[:2] + (1,))], axis=2)
    r3 = np.concatenate([r, np.zeros((3, 1))], axis=1)
    assert np.abs(object_wrench(r3, f3, d.compensating_torques)).max() < 1e-9


def test_point_contact_methods_refuse_torque_layouts():
    layout = load_layout("handles-2")
    f = np.ones((3, 2, 3))
    for method in ("yn", "two-finger"):
        with pytest.raises(MethodError, match="point contacts only"):
            decompose(f, layout.contact_positions, method, torques=np.ones((3, 2, 3)), contacts=layout.contacts())


def test_missing_torques_make_the_sample_missing_and_others_stand():
    layout = load_layout("soft-fingers-3")
    rng = np.random.default_rng(10)
    f = rng.normal(size=(5, 3, 3))
    tau = rng.normal(size=(5, 3, 3)) * 0.01
    tau[2, 1, 0] = np.nan
    d = decompose(f, layout.contact_positions, "ifdt", torques=tau, contacts=layout.contacts())
    assert list(d.status) == ["ok", "ok", "missing", "ok", "ok"]
    assert np.all(np.isnan(d.compensating_torques[2])) and np.all(np.isfinite(d.compensating_torques[[0, 1, 3, 4]]))


#: two point contacts and a soft finger whose characteristic length (0.123 m) is 2.7 times their
#: spread: each block has a singular value of 0.06-0.10 beside ones of 0.7-0.8 and the root
#: relaxation is 5.5% above the optimum (docs/performance.md, Wrench contacts)
LOPSIDED_R = np.array([[-0.09319157646790563, -0.08381511754804105, 0.016255708427331244],
                       [-0.06291338981919246, -0.015641774616729047, 0.0727309369586881],
                       [-0.0438926439675961, -0.05265820845047556, 0.005940242995677247]])
LOPSIDED_NORMALS = np.array([[-0.36273026988880974, 0.903636629044118, -0.22774458051987614],
                             [0.8924441494062197, 0.3226903270630594, 0.3153004805111225],
                             [-0.6673061541106622, 0.49737359785909213, -0.5543663056488366]])
LOPSIDED_F = np.array([[2.132327732729945, -1.5142925921893091, -3.7252400845593456],
                       [-2.140104643693957, 4.711392940047706, -0.11910708123246407],
                       [3.4655758031740094, 12.822451853334558, -5.99706638712164]])
LOPSIDED_TAU = np.array([[0.04422381893863945, -0.13387171317748026, 0.15396316789594391],
                         [0.05304274015358737, 0.1506432514117231, 0.2758741987610866],
                         [-0.08339925437265777, 0.07970002728247262, -0.20359556309954102]])


def test_a_lopsided_sample_certifies_within_the_node_budget():
    """Where the blocks are that lopsided, a node's barrier path that leaves the central path
    stalls above its parent's bound, and the tree ran out of its budget (2,000 nodes) with a gap
    of 1.4e-3. Certified within the budget, and not below an independent multistart solve."""
    contacts = Contacts(models=("point", "point", "soft_finger"), normals=LOPSIDED_NORMALS,
                        length_m=0.1231512207589385)
    d = decompose(LOPSIDED_F[None], LOPSIDED_R, "ifdt", torques=LOPSIDED_TAU[None], contacts=contacts)
    assert d.diagnostics["certified"][0], d.diagnostics["gap"][0]
    reference = multistart_optimum(LOPSIDED_R, contacts, LOPSIDED_F, LOPSIDED_TAU)
    value, bound = float(d.objective[0]), float(d.diagnostics["upper_bound"][0])
    assert value >= reference * (1 - 1e-6) - 1e-9
    assert bound - value <= CERTIFIED_GAP * bound
