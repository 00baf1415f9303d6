"""IFDT for a batch of samples: relaxation bound, a solver's primal points, global search, assembly.

Every solver (the registry SOLVERS) only proposes primal points in normalised null-space
coordinates; the bound, the choice of the best point, the search where the bound is not met and
the mapping back to newtons happen here once, so every solver's rows carry the same certificate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .branch import branch_and_bound
from .ipopt import solve_local
from .problem import Group, ray_to_boundary, split_groups
from .relaxation import RelaxationResult, shor_bound, zero_bound
from .search import CERTIFIED_GAP, POOL, relative_gap, search_sample


@dataclass(frozen=True)
class Proposal:
    """A solver's primal points for one group: z (S, m) normalised, status (S,) 'ok'/'failed',
    iterations (S,), seconds (S,) spent per sample."""

    z: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    seconds: np.ndarray


def propose_batch(group: Group, relaxation: RelaxationResult, restart: np.ndarray) -> Proposal:
    """The batched solver: the relaxation's own candidate (the Newton path of relaxation.py)."""
    s = group.index.size
    return Proposal(z=relaxation.candidate, status=np.full(s, "ok", dtype=object),
                    iterations=relaxation.iterations, seconds=np.zeros(s))


def propose_ipopt(group: Group, relaxation: RelaxationResult, restart: np.ndarray) -> Proposal:
    """IPOPT sample by sample, warm-started from the previous sample's point and multipliers.

    A sample that follows a gap or a failure starts cold from the projection of its forces onto
    the null space, pushed to the boundary (never from f_c = 0, a stationary point).
    """
    s, m = group.index.size, group.basis.shape[1]
    z = np.zeros((s, m))
    status = np.full(s, "failed", dtype=object)
    iterations = np.zeros(s, dtype=np.int64)
    seconds = np.zeros(s)
    previous = None
    for k in range(s):
        forces = group.forces[k]
        warm = previous is not None and not restart[k]
        start = ray_to_boundary(group.blocks, forces[None], (previous.z if warm else _cold_direction(group, k))[None])[0]
        if not np.any(start):
            start, warm = relaxation.candidate[k], False
        local = solve_local(forces, group.basis, start, previous.lam_g if warm else None)
        z[k], status[k], iterations[k], seconds[k] = local.z, local.status, local.iterations, local.seconds
        previous = local if local.status == "ok" else None
    return Proposal(z=z, status=status, iterations=iterations, seconds=seconds)


def _cold_direction(group: Group, k: int) -> np.ndarray:
    return np.einsum("ndm,nd->m", group.blocks, group.forces[k])


SOLVERS: dict[str, Callable[[Group, RelaxationResult, np.ndarray], Proposal]] = {
    "batch": propose_batch,
    "ipopt": propose_ipopt,
}


def _certify(group: Group, k: int, z: np.ndarray, bound: float, hint: np.ndarray, carried: list,
             starts: int, nodes: int) -> tuple[np.ndarray, float, int, list]:
    """Best point and proven bound for one sample the relaxation left open.

    Cheap first: local solves from the previous sample's local maxima, then branch and bound.
    Only if that does not certify: the full multi-start search, then branch and bound again.
    Returns z, the bound, the iterations and nodes spent, and the local maxima to carry on.
    """
    blocks, basis, forces = group.blocks, group.basis, group.forces[k]
    proof = zero_bound(blocks, forces)
    if proof is not None and relative_gap(proof, 0.0) <= CERTIFIED_GAP:
        return np.zeros_like(z), min(proof, bound), 0, []
    spent, pool = 0, []
    rounds = ([(0, carried)] if carried else []) + [(starts, [])]
    for count, previous in rounds:
        z, iterations, found = search_sample(blocks, basis, forces, z, bound, count, hint, previous)
        pool = sorted(pool + found, key=lambda q: -float(q @ q))[:POOL]
        spent += iterations
        if relative_gap(bound, float(z @ z)) > CERTIFIED_GAP and nodes > 0:
            found_by = z
            try:
                z, bound, used = branch_and_bound(blocks, forces, z, bound, nodes, CERTIFIED_GAP)
            except np.linalg.LinAlgError:
                used = 0  # a node's linear algebra broke down: keep the feasible point and bound we have
            spent += used
            if z is not found_by:  # a relaxation's point: polish it to the local maximum it is near
                z, polished = _polish_locally(blocks, basis, forces, z)
                spent += polished
        if relative_gap(bound, float(z @ z)) <= CERTIFIED_GAP:
            break
    return z, bound, spent, pool


def _polish_locally(blocks, basis, forces, z) -> tuple[np.ndarray, int]:
    """One local solve from z; the better of the two (both feasible)."""
    local = solve_local(forces, basis, z)
    polished = ray_to_boundary(blocks, forces[None], local.z[None])[0]
    return (polished if np.all(np.isfinite(polished)) and polished @ polished > z @ z else z), local.iterations


@dataclass(frozen=True)
class IfdtSolution:
    """IFDT results in newtons: compensating (S, N, d) [N, object frame], status, iterations,
    solve_us [us], upper_bound [N^2], gap, certified (see DESIGN section 5)."""

    compensating: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    solve_us: np.ndarray
    upper_bound: np.ndarray
    gap: np.ndarray
    certified: np.ndarray


def solve_ifdt(forces: np.ndarray, contact_positions: np.ndarray, restart: np.ndarray,
               solver: str = "batch", search_starts: int = 8, branch_nodes: int = 200) -> IfdtSolution:
    """Certified IFDT for valid samples: forces (S, N, d) [N], contact_positions (N, d) [m].

    Samples the relaxation does not certify get a global search (at most search_starts local
    solves) and then branch and bound (at most branch_nodes relaxations)."""
    from .kernel import warm_up

    warm_up()  # compiling or loading the kernel is not part of any sample's time
    propose = SOLVERS[solver]
    s, n, d = forces.shape
    compensating = np.zeros((s, n, d))
    status = np.full(s, "ok", dtype=object)
    iterations = np.zeros(s, dtype=np.int64)
    solve_us = np.zeros(s)
    upper = np.zeros(s)
    gap = np.zeros(s)
    broken = np.zeros(s, dtype=bool)
    for group in split_groups(forces, contact_positions):
        if group.basis.shape[1] == 0:
            continue  # no compensating force is possible (e.g. every force zero): f_c = 0, bound 0
        start = time.perf_counter()
        relaxation = shor_bound(group.blocks, group.forces)
        shared = (time.perf_counter() - start) / group.index.size
        # a sample follows the previous one of its group only if nothing lies between them
        follows = np.r_[False, np.diff(group.index) == 1]
        group_restart = restart[group.index] | ~follows
        proposal = propose(group, relaxation, group_restart)
        ok = proposal.status == "ok"
        z = np.where(ok[:, None], ray_to_boundary(group.blocks, group.forces, np.where(ok[:, None], proposal.z, 0.0)), 0.0)
        # the relaxation's candidate is feasible too: never return less than it
        better = np.sum(relaxation.candidate**2, axis=1) > np.sum(z**2, axis=1)
        z[better] = relaxation.candidate[better]
        seconds = proposal.seconds + shared
        bound = relaxation.upper_bound.copy()
        gaps = relative_gap(bound, np.sum(z**2, axis=1))
        previous, pool = -2, []
        for k in np.flatnonzero(gaps > CERTIFIED_GAP):
            t0 = time.perf_counter()
            # local maxima of the previous sample, if this one follows it directly
            carried = pool if previous == k - 1 and not group_restart[k] else []
            z[k], bound[k], spent, pool = _certify(group, k, z[k], float(bound[k]), relaxation.maximiser[k],
                                                   carried, search_starts, branch_nodes)
            proposal.iterations[k] += spent
            previous = k
            seconds[k] += time.perf_counter() - t0
        compensating[group.index] = (z @ group.basis.T).reshape(-1, n, d) * group.scale[:, None, None]
        iterations[group.index] = proposal.iterations
        solve_us[group.index] = seconds * 1e6
        reached = np.sum(z**2, axis=1)
        with np.errstate(over="ignore"):  # beyond ~1e154 N the bound in N^2 is inf (and 0 stays 0)
            upper[group.index] = np.maximum(bound, reached) * group.scale * group.scale
        # in normalised units: in N^2 the values over- or underflow beyond ~1e154 or ~1e-154 N
        gap[group.index] = relative_gap(np.maximum(bound, reached), reached)
        # a bound below a feasible point means a numerical breakdown: never a certificate
        broken[group.index] = reached > bound * (1 + 1e-9) + 1e-300
    return IfdtSolution(compensating=compensating, status=status, iterations=iterations,
                        solve_us=solve_us, upper_bound=upper, gap=gap,
                        certified=(gap <= CERTIFIED_GAP) & ~broken)
