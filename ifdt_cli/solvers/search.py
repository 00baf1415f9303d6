"""Global search for samples whose candidate the relaxation cannot certify.

The feasible set is convex and contains 0, so every direction u gives a boundary point t*(u) u
and the optimum is the best of them (DESIGN section 8). The search scores many directions at once
(the relaxation's candidate, one direction per contact that lets that contact's CF follow its force,
the basis directions and quasi-random ones), runs IPOPT from the most promising, and where the
live contacts are as many as the null-space dimension also solves for the corners where every
ball constraint is active, which an interior path alone tends to miss. It stops as soon as a point
meets the relaxation's bound (certified) or the budget of local solves is spent; the result is never
below the best start.
"""

from __future__ import annotations

import zlib

import numpy as np

from .ipopt import solve_local
from .problem import constraint_values, ray_to_boundary

#: gap at which a sample counts as certified (DESIGN section 5)
CERTIFIED_GAP = 1e-6
#: the "tiny" of the gap's denominator, relative to the square of the largest contact force: a
#: bound below it is zero to rounding (the objective of a normalised sample is of order 1)
TINY_BOUND = 1e-12
DIRECTIONS = 256
#: local solves from other starts that must end at the best value before the search stops
CONFIRMATIONS = 2
#: local maxima carried from one sample to the next
POOL = 4


def relative_gap(upper_bound: np.ndarray, objective: np.ndarray, scale: np.ndarray | float = 1.0) -> np.ndarray:
    """(upper_bound - objective) / max(upper_bound, tiny), clipped at 0; scale [N] is the largest
    contact force (1 for normalised samples)."""
    tiny = TINY_BOUND * np.asarray(scale, dtype=float) ** 2
    return np.maximum(upper_bound - objective, 0.0) / np.maximum(upper_bound, np.maximum(tiny, 1e-300))


def search_sample(blocks: np.ndarray, basis: np.ndarray, forces: np.ndarray, best: np.ndarray,
                  upper_bound: float, starts: int, hint: np.ndarray | None = None,
                  previous: list[np.ndarray] | None = None) -> tuple[np.ndarray, int, list[np.ndarray]]:
    """Improve one normalised sample's best point z (m,) towards the bound.

    hint: a point worth starting from even if infeasible (the relaxation's maximiser);
    previous: the local maxima found for the previous sample, tried first: along a trial every
    branch moves little between samples, and the global optimum jumps between known branches.
    The search ends when the bound is met, when CONFIRMATIONS further local solves from other
    starts end at the best value found (to 1e-9), or after `starts` local solves (not counting
    those from `previous`). Returns the best feasible z, the local-solver iterations spent and the
    distinct local maxima found (best first, at most POOL), to pass on to the next sample.
    """
    m = basis.shape[1]
    directions, points = _directions(blocks, forces, best, m, hint)
    values = np.sum(points**2, axis=1)
    order = np.argsort(-values)
    best_value = float(best @ best)
    if values.max() > best_value:
        best, best_value = points[order[0]], float(values.max())
    # Boundary points first; where a direction leaves the set at once, IPOPT starts from the
    # direction itself (it accepts infeasible starts), never from 0.
    lengths = np.linalg.norm(directions, axis=1, keepdims=True)
    top = np.where(values[order, None] > 0, points[order], directions[order] / np.maximum(lengths[order], 1e-300))
    carried = [p for p in (previous or []) if np.any(p)]
    iterations = 0
    confirmed = -1       # local solves, after the first, that ended at the best value
    optima: list[np.ndarray] = []
    live = np.einsum("ndm->n", np.abs(blocks)) > 0
    for z0 in carried + _distinct(top, starts):
        if relative_gap(np.array(upper_bound), np.array(best_value)) <= CERTIFIED_GAP or confirmed >= CONFIRMATIONS:
            break
        local = solve_local(forces, basis, z0)
        iterations += local.iterations
        reached = 0.0
        for z in (local.z, _corner(blocks, forces, local.z, live)):
            if z is None or not np.all(np.isfinite(z)):
                continue
            z = ray_to_boundary(blocks, forces[None], z[None])[0]
            value = float(z @ z)
            reached = max(reached, value)
            if value > 0 and all(np.linalg.norm(z - q) > 1e-6 * np.sqrt(value) for q in optima):
                optima.append(z)
            if value > best_value:
                best, best_value = z, value
        if reached > best_value * (1 - 1e-9):
            confirmed = confirmed + 1 if reached <= best_value * (1 + 1e-9) and confirmed >= 0 else max(confirmed, 0)
    optima.sort(key=lambda q: -float(q @ q))
    return best, iterations, optima[:POOL]


def _directions(blocks, forces, best, m, hint=None):
    """Starting directions and their boundary points: current best, the hint, per-contact force
    directions, +-basis, random ones, and where all of those leave the set at once the most
    interior direction of the cone every feasible point lies in."""
    per_contact = np.einsum("ndm,nd->nm", blocks, forces)
    seed = zlib.crc32(np.ascontiguousarray(forces).tobytes())  # same sample, same search
    rng = np.random.default_rng(seed)
    extra = [d[None] for d in (hint,) if d is not None]
    directions = np.vstack([best[None], *extra, per_contact, np.eye(m), -np.eye(m), rng.normal(size=(DIRECTIONS, m))])
    points = ray_to_boundary(blocks, np.broadcast_to(forces, (len(directions),) + forces.shape), directions)
    if not np.any(points):
        interior = _interior_direction(per_contact)
        if interior is not None:
            directions = np.vstack([interior[None], directions])
            points = np.vstack([ray_to_boundary(blocks, forces[None], interior[None]), points])
    return directions, points


def _interior_direction(cone: np.ndarray) -> np.ndarray | None:
    """u maximising min_i c_i . u / |c_i| over the box |u| <= 1 (an LP), None if not positive.

    Every feasible z has c_i . z >= 0, so where that cone is thin, random directions leave the
    feasible set at once while this one does not.
    """
    from scipy.optimize import linprog

    rows = cone[np.linalg.norm(cone, axis=1) > 0]
    if rows.shape[0] == 0:
        return None
    unit = rows / np.linalg.norm(rows, axis=1, keepdims=True)
    m = cone.shape[1]
    # variables (u, s): maximise s subject to s - unit . u <= 0
    res = linprog(np.r_[np.zeros(m), -1.0], A_ub=np.c_[-unit, np.ones(len(unit))], b_ub=np.zeros(len(unit)),
                  bounds=[(-1, 1)] * m + [(None, 1)], method="highs")
    if res.status != 0 or res.x[-1] <= 0:
        return None
    return res.x[:m]


def _distinct(points: np.ndarray, count: int) -> list[np.ndarray]:
    """Up to `count` points, skipping near-duplicates of points already chosen."""
    chosen: list[np.ndarray] = []
    if count <= 0:
        return chosen
    for p in points:
        norm = np.linalg.norm(p)
        if norm == 0:
            continue
        if all(np.linalg.norm(p - q) > 1e-3 * max(norm, 1e-300) for q in chosen):
            chosen.append(p)
        if len(chosen) == count:
            break
    return chosen


def _corner(blocks, forces, z, live, steps: int = 30):
    """Newton's method on g_i(z) = 0 for every live contact, when that system is square."""
    a = blocks[live]
    f = forces[live]
    if a.shape[0] != a.shape[2]:
        return None
    z = z.copy()
    for _ in range(steps):
        x = np.einsum("ndm,m->nd", a, z)
        g = np.sum(x * x, axis=1) - np.sum(f * x, axis=1)
        jac = np.einsum("nd,ndm->nm", 2 * x - f, a)
        try:
            dz = np.linalg.solve(jac, -g)
        except np.linalg.LinAlgError:
            return None
        z = z + dz
        if np.linalg.norm(dz) <= 1e-14 * max(np.linalg.norm(z), 1e-300):
            break
    if np.max(constraint_values(blocks, forces[None], z[None])) > 1e-9:
        return None
    return z
