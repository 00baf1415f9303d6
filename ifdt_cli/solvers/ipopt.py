"""IFDT with CasADi + IPOPT: one compiled NLP per problem shape, warm-started sample to sample.

The NLP is posed in null-space coordinates (problem.py): minimise -|z|^2 subject to
|A_i z|^2 - f_i . A_i z <= 0. Its parameters are the normalised forces and the blocks A_i of the
orthonormal null-space basis of W(r), so the positions enter as parameters too and one solver
serves every layout and every sample of a shape (N contacts, d dimensions, m null-space
dimensions). Posing it in z removes the equality constraints W f_c = 0, which are redundant for
two contacts in space (rank 5 of 6) and would make IPOPT refuse the problem.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

#: IPOPT return codes onto our statuses; anything not listed counts as failed.
IPOPT_STATUS = {
    "Solve_Succeeded": "ok",
    "Solved_To_Acceptable_Level": "ok",
    "Feasible_Point_Found": "ok",
    "Maximum_Iterations_Exceeded": "failed",
    "Restoration_Failed": "failed",
    "Infeasible_Problem_Detected": "failed",
    "Search_Direction_Becomes_Too_Small": "failed",
    "Error_In_Step_Computation": "failed",
    "Invalid_Number_Detected": "failed",
    "Diverging_Iterates": "failed",
}

#: Chosen by measurement (scripts/bench.py): a warm start close to the optimum needs a small
#: initial barrier parameter, otherwise IPOPT first walks back into the interior.
IPOPT_OPTIONS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.tol": 1e-10,
    "ipopt.acceptable_tol": 1e-8,
    "ipopt.max_iter": 200,
    "ipopt.mu_strategy": "adaptive",
    "ipopt.bound_push": 1e-9,
    "ipopt.bound_frac": 1e-9,
    # IPOPT relaxes every inequality by 1e-8 by default; its answers must be feasible as they are.
    "ipopt.bound_relax_factor": 0.0,
}
WARM_OPTIONS = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.mu_init": 1e-6,
}


@dataclass
class LocalSolution:
    """One IPOPT run: z (m,), multipliers of the N ball constraints, status, iterations."""

    z: np.ndarray
    lam_g: np.ndarray
    status: str
    iterations: int
    seconds: float


@lru_cache(maxsize=32)
def _solver(n: int, d: int, m: int, warm: bool) -> ca.Function:
    z = ca.SX.sym("z", m)
    p = ca.SX.sym("p", n * d + n * d * m)
    forces = p[: n * d]
    blocks = ca.reshape(p[n * d:], n * d, m)       # column-major: the basis matrix N
    x = ca.mtimes(blocks, z)
    g = ca.vertcat(*[ca.sumsqr(x[i * d:(i + 1) * d]) - ca.dot(forces[i * d:(i + 1) * d], x[i * d:(i + 1) * d])
                     for i in range(n)])
    options = dict(IPOPT_OPTIONS)
    if warm:
        options.update(WARM_OPTIONS)
    return ca.nlpsol(f"ifdt_{n}_{d}_{m}_{'warm' if warm else 'cold'}", "ipopt",
                     {"x": z, "p": p, "f": -ca.sumsqr(z), "g": g}, options)


def parameters(forces: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Flatten one sample's normalised forces (N, d) and the basis (N*d, m) into the NLP parameter."""
    return np.concatenate([forces.ravel(), basis.ravel(order="F")])


def solve_local(forces: np.ndarray, basis: np.ndarray, z0: np.ndarray,
                lam_g0: np.ndarray | None = None) -> LocalSolution:
    """One IPOPT solve of one normalised sample from z0 (warm-started when multipliers are given)."""
    n, d = forces.shape
    m = basis.shape[1]
    solver = _solver(n, d, m, lam_g0 is not None)
    args = {"x0": z0, "p": parameters(forces, basis), "lbg": -np.inf, "ubg": 0.0}
    if lam_g0 is not None:
        args["lam_g0"] = lam_g0
    start = time.perf_counter()
    sol = solver(**args)
    seconds = time.perf_counter() - start
    stats = solver.stats()
    if stats.get("return_status") == "User_Requested_Stop":
        raise KeyboardInterrupt  # CasADi catches Ctrl-C inside IPOPT and only stops the solve
    status = IPOPT_STATUS.get(stats.get("return_status", ""), "failed")
    return LocalSolution(z=np.asarray(sol["x"]).ravel(), lam_g=np.asarray(sol["lam_g"]).ravel(),
                         status=status, iterations=int(stats.get("iter_count", 0)), seconds=seconds)
