"""Independent reference solvers and the paper's cases, shared by the method tests."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from ifdt_cli.grasp import grasp_matrix

SQ3 = np.sqrt(3.0)
#: Paper section III (Fig. 4): r_1 + r_2 + r_3 = 0, planar.
PAPER_POSITIONS = np.array([[0.0, -2.0], [SQ3, 1.0], [-SQ3, 1.0]])


def paper_forces(eps: float) -> np.ndarray:
    """f_1 = [1, 2], f_2 = [-eps, -1], f_3 = [eps, -1] [N] (paper section III)."""
    return np.array([[1.0, 2.0], [-eps, -1.0], [eps, -1.0]])


def multistart_ifdt(forces: np.ndarray, positions: np.ndarray, starts: int = 40, seed: int = 0) -> float:
    """Best |f_c|^2 found by SLSQP in the original variables (W f_c = 0 as an equality) from many
    random starts: an independent check that knows nothing of null spaces or relaxations."""
    n, d = forces.shape
    w = grasp_matrix(positions)
    f = forces.ravel()
    scale = max(np.max(np.linalg.norm(forces, axis=1)), 1e-300)
    rng = np.random.default_rng(seed)
    cons = [{"type": "eq", "fun": lambda x: w @ x, "jac": lambda x: w},
            {"type": "ineq", "fun": lambda x: np.array([x[i*d:(i+1)*d] @ (f[i*d:(i+1)*d] / scale) - x[i*d:(i+1)*d] @ x[i*d:(i+1)*d]
                                                        for i in range(n)])}]
    best = 0.0
    for _ in range(starts):
        x0 = (f / scale) * rng.uniform(0, 1, size=n * d) + 0.3 * rng.normal(size=n * d)
        res = minimize(lambda x: -x @ x, x0, jac=lambda x: -2 * x, constraints=cons, method="SLSQP",
                       options={"maxiter": 300, "ftol": 1e-12})
        x = res.x
        feasible = (np.max(np.abs(w @ x)) < 1e-8 and
                    all(x[i*d:(i+1)*d] @ x[i*d:(i+1)*d] <= x[i*d:(i+1)*d] @ (f[i*d:(i+1)*d] / scale) + 1e-8 for i in range(n)))
        if feasible:
            best = max(best, float(x @ x))
    return best * scale**2


def random_case(rng: np.random.Generator, n: int, d: int, squeeze: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Random contacts and forces with some inward squeeze: positions (n, d) [m], forces (n, d) [N]."""
    positions = rng.normal(size=(n, d))
    inward = -positions / np.linalg.norm(positions, axis=1, keepdims=True)
    forces = rng.normal(size=(n, d)) + squeeze * inward
    return positions, forces


def local_maxima(forces: np.ndarray, positions: np.ndarray, starts: int = 60, seed: int = 0,
                 tolerance: float = 1e-3) -> list[tuple[float, np.ndarray]]:
    """Distinct local maxima (|f_c|^2 [N^2], f_c (n, d) [N]) found by SLSQP from many random
    starts, best first; two are distinct when their f_c differ by more than `tolerance` of the
    best one's length. Independent of the package: original variables, no null space."""
    n, d = forces.shape
    w = grasp_matrix(positions)
    f = forces.ravel()
    rng = np.random.default_rng(seed)

    def slack(x):
        return np.array([x[i*d:(i+1)*d] @ f[i*d:(i+1)*d] - x[i*d:(i+1)*d] @ x[i*d:(i+1)*d] for i in range(n)])

    cons = [{"type": "eq", "fun": lambda x: w @ x, "jac": lambda x: w}, {"type": "ineq", "fun": slack}]
    found: list[tuple[float, np.ndarray]] = []
    for _ in range(starts):
        x0 = f * rng.uniform(0, 1, size=n * d) + 0.3 * np.abs(f).max() * rng.normal(size=n * d)
        res = minimize(lambda x: -x @ x, x0, jac=lambda x: -2 * x, constraints=cons, method="SLSQP",
                       options={"maxiter": 500, "ftol": 1e-14})
        x = res.x
        if res.success and np.max(np.abs(w @ x)) < 1e-9 and np.min(slack(x)) > -1e-10 and x @ x > 0:
            found.append((float(x @ x), x.reshape(n, d)))
    found.sort(key=lambda item: -item[0])
    distinct: list[tuple[float, np.ndarray]] = []
    for value, fc in found:
        if all(np.linalg.norm(fc - other) > tolerance * np.sqrt(found[0][0]) for _, other in distinct):
            distinct.append((value, fc))
    return distinct
