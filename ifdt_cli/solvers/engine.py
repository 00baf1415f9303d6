"""IFDT for a batch of samples: relaxation bound, a solver's primal points, global search, assembly.

Every solver (the registry SOLVERS) only proposes primal points in normalised null-space
coordinates; the bound, the choice of the best point, the search where the bound is not met and
the mapping back to newtons happen here once, so every solver's rows carry the same certificate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..grasp import layout_basis
from ..model import Decomposition
from .compiled import kernel, prepare, prepare_stepping
from .problem import CERTIFIED_GAP, Group, ray_to_boundary, relative_gap, split_groups
from .relaxation import RelaxationResult, contact_grams, shor_bound, zero_bound

#: node relaxations per open sample at most (docs/design.md, section 6.5)
BRANCH_NODES = 2000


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
                    iterations=relaxation.iterations.copy(), seconds=np.zeros(s))


def propose_ipopt(group: Group, relaxation: RelaxationResult, restart: np.ndarray) -> Proposal:
    """IPOPT sample by sample, warm-started from the previous sample's point and multipliers.

    A sample that follows a gap or a failure starts cold from the projection of its forces onto
    the null space, pushed to the boundary (never from f_c = 0, a stationary point).
    """
    from .ipopt import solve_local      # CasADi loads only for the runs that ask for IPOPT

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


@dataclass
class GroupCarry:
    """What the solver carries from one call to the next for the samples of one group (one set of
    zero-force contacts): the trial's index of its last sample, the relaxation path's memory, its
    blocks' relaxation.contact_grams (made with the carry), and the kernels' states of
    certify.certify_open and basins.track_basins (None before their first call)."""

    last: int = -2
    relaxation: np.ndarray = field(default_factory=lambda: np.zeros(2))
    grams: tuple[np.ndarray, np.ndarray] | None = None
    certify: Any = None
    basins: Any = None


@dataclass
class SolverState:
    """What :func:`solve_ifdt` carries from one call to the next where the calls are consecutive
    pieces of one trial (a stepping caller, see ifdt_cli/online.py): the samples given so far and
    a GroupCarry per group. The pieces' results are those of one call on all their samples, except
    a runner-up that a later piece's basin switch would revise backwards (basins.track_basins
    follows a switch back only through the samples of its own call)."""

    samples: int = 0
    groups: dict[bytes, GroupCarry] = field(default_factory=dict)
    basis: np.ndarray | None = None     # the positions' null-space basis, computed at the first call

    @staticmethod
    def warm_up() -> None:
        """Compile (or load from numba's cache) the entry kernels' stepping variants (with their
        state) now, so that no sample's time includes it: the engine's warm-up calls with a state,
        once per process (compiled.prepare_stepping)."""
        prepare_stepping()


def certify_group(group: Group, open_index: np.ndarray, restart: np.ndarray, z: np.ndarray, bound: np.ndarray,
                  relaxation: RelaxationResult, nodes: int,
                  carried: GroupCarry | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Follows, certificates, ascents and branch and bound (kernels/certify.py) for the samples of
    one group that the relaxation left open.

    Parameters
    ----------
    group : Group
        The samples (problem.split_groups).
    open_index : (K,) int ndarray
        The open samples' rows in the group.
    restart : (S,) bool ndarray
        True where a sample does not continue the previous one.
    z : (S, m) ndarray
        Each sample's best point (normalised); the open ones' are replaced in place.
    bound : (S,) ndarray
        Each sample's proven bound on |z|^2 (normalised); lowered in place.
    relaxation : RelaxationResult
        The group's root relaxation.
    nodes : int
        Node relaxations per open sample at most.
    carried : GroupCarry, optional
        The group's state from the previous call of a stepping caller (updated); None: a call of
        its own.

    Returns
    -------
    spent : (K,) int ndarray
        Nodes spent per open sample.
    kkt : (K,) bool ndarray
        Whether its point is a verified KKT point.
    seconds : float
        Time taken [s].
    """
    certify_open = kernel("certify_open")   # loaded (or compiled) outside the timing
    start = time.perf_counter()
    # an open sample carries the previous open one's local maxima and certificate unless the data
    # had a gap since (samples certified at the root in between do not break the chain)
    carry = np.zeros(open_index.size, dtype=bool)
    if open_index.size > 1:
        carry[1:] = ~restart[open_index[1:]]
    state = ()
    if carried is not None:
        carry[0] = carried.certify is not None and not restart[open_index[0]]
        if carried.certify is None:
            from .kernels.certify import open_state   # numba: imported where a state is first made

            carried.certify = open_state(*group.blocks.shape)
        state = (carried.certify,)
    found, proven, spent, kkt = certify_open(group.blocks, group.forces, open_index, carry, bound, z, nodes,
                                             CERTIFIED_GAP, *state)
    z[open_index], bound[open_index] = found, np.minimum(bound[open_index], proven)
    # where nothing better than f_c = 0 was found and the kernel's own proof (kernels/zero.py) did
    # not close, the bound may still tend to 0 only in the limit: an LP proves it exactly
    # (relaxation.zero_bound)
    zero = open_index[(found**2).sum(axis=1) == 0.0]
    for k in zero[relative_gap(bound[zero], np.zeros(zero.size)) > CERTIFIED_GAP]:
        proof = zero_bound(group.blocks, group.forces[k])
        if proof is not None:
            bound[k] = min(bound[k], proof)
    return spent, kkt, time.perf_counter() - start


def solve_ifdt(forces: np.ndarray, contact_positions: np.ndarray, restart: np.ndarray,
               solver: str = "batch", branch_nodes: int = BRANCH_NODES,
               state: SolverState | None = None, basis: np.ndarray | None = None) -> Decomposition:
    """Certified IFDT for valid samples: forces (S, N, d) [N], contact_positions (N, d) [m].

    Samples the relaxation does not certify get local ascents and then branch and bound (at most
    branch_nodes node relaxations each). Returns the decomposition with the diagnostics that
    ``methods.ifdt.Ifdt.columns`` declares, and ``nodes``: (S,) branch-and-bound nodes spent per
    sample (0 where the root certified). state: carried from the previous call where these samples
    continue its trial (updated here; the batch solver only), None for samples of their own. For
    contacts that transmit torques, forces are the metric coordinates (S, N, D) and basis their
    null-space basis (problem.split_groups); the results are then in the same coordinates
    (compensating (S, N, D), bounds in the metric)."""
    if state is None or state.basis is None:
        # compiling or loading the kernels is not part of any sample's time; certify_open only
        # where a sample needs it (on a cold cache it compiles meanwhile in a process of its own)
        prepare(("shor_path", "track_basins"))
    track_basins = kernel("track_basins")
    propose = SOLVERS[solver]
    if state is not None and solver != "batch":
        raise ValueError(f"the {solver} solver carries no state from call to call")
    s, n, d = forces.shape
    columns: dict[str, np.ndarray] | None = None   # made where the samples fall in several groups
    # wrench problems (a basis of their own) warm-start their root from the previous sample and
    # ascend from their cold starts by corners (see docs/performance.md, Wrench contacts); the
    # force problems keep their paths bit for bit
    wrench = basis is not None
    if state is not None:
        if state.basis is None:
            state.basis = layout_basis(contact_positions) if basis is None else basis
        basis = state.basis
    for group in split_groups(forces, contact_positions, basis):
        if group.basis.shape[1] == 0:
            continue  # no compensating force is possible (e.g. every force zero): f_c = 0, bound 0
        carried = None
        if state is not None:
            key = group.zero.tobytes()   # a group's key from call to call
            carried = state.groups.get(key)
            if carried is None:
                # a wrench group's root memory has room for its last multipliers: a warm first
                # sample polishes from them, as it would in one call (kernels/shor.py, shor_path)
                carried = state.groups[key] = GroupCarry(
                    relaxation=np.zeros(2 + group.blocks.shape[0] if wrench else 2),
                    grams=contact_grams(group.blocks))
        # a sample follows the previous one of its group only if nothing lies between them
        first = carried is not None and carried.last == state.samples + group.index[0] - 1
        size = group.index.size
        every = size == s    # the group is the batch: its columns are the result's, nothing to scatter
        follows = np.empty(size, dtype=bool)
        follows[0] = first
        if size > 1:
            follows[1:] = group.index[1:] - group.index[:-1] == 1
        group_restart = (restart if every else restart[group.index]) | ~follows
        start = time.perf_counter()
        relaxation = shor_bound(group.blocks, group.forces, follows=~group_restart,
                                memory=None if carried is None else carried.relaxation, warm=wrench,
                                grams=None if carried is None else carried.grams)
        shared = (time.perf_counter() - start) / group.index.size
        proposal = propose(group, relaxation, group_restart)
        if proposal.z is relaxation.candidate:
            z = relaxation.candidate.copy()  # on the boundary already (relaxation.shor_bound)
        else:
            ok = proposal.status == "ok"
            z = np.where(ok[:, None], ray_to_boundary(group.blocks, group.forces, np.where(ok[:, None], proposal.z, 0.0)),
                         0.0)
            # the relaxation's candidate is feasible too: never return less than it
            better = (relaxation.candidate**2).sum(axis=1) > (z**2).sum(axis=1)
            z[better] = relaxation.candidate[better]
        seconds = proposal.seconds + shared
        bound = relaxation.upper_bound.copy()
        gaps = relative_gap(bound, (z**2).sum(axis=1))
        open_index = (gaps > CERTIFIED_GAP).nonzero()[0]
        exact = gaps <= 1e-12      # the root's dual polish ended on this very point: a KKT point
        group_nodes = np.zeros(size, dtype=np.int64)
        if open_index.size and branch_nodes > 0:
            spent, kkt, taken = certify_group(group, open_index, group_restart, z, bound, relaxation, branch_nodes,
                                              carried)
            exact[open_index] = kkt     # the basins need not polish these again
            proposal.iterations[open_index] += spent
            group_nodes[open_index] = spent
            # the compiled call covers all open samples: its time is shared by the work each took
            work = 1 + spent
            seconds[open_index] += taken * work / work.sum()
        # other local maxima: the runner-up basin and the samples where the optimum changes basin
        start = time.perf_counter()
        if carried is None and not wrench:
            second, jumped = track_basins(group.blocks, group.forces, z, group_restart, exact)
        else:
            if carried is None or carried.basins is None:
                from .kernels.basins import basin_state   # numba: imported where a state is first made

            if carried is None:
                basins = basin_state(group.blocks.shape[2], wrench)     # a fresh state: as None, with the flag
            else:
                if carried.basins is None:
                    carried.basins = basin_state(group.blocks.shape[2], wrench)
                basins = carried.basins
            second, jumped = track_basins(group.blocks, group.forces, z, group_restart, exact, basins)
            if carried is not None:
                carried.last = state.samples + int(group.index[-1])
        seconds += (time.perf_counter() - start) / group.index.size
        reached = (z**2).sum(axis=1)
        found = {"compensating": (z @ group.basis.T).reshape(-1, n, d) * group.scale[:, None, None],
                 "status": np.full(size, "ok", dtype=object), "iterations": proposal.iterations,
                 "solve_us": seconds * 1e6, "switch": jumped, "nodes": group_nodes}
        # beyond ~1e154 N the values in N^2 are inf (and 0 stays 0); a margin of f_c = 0 is NaN
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            found["runner_up"] = second * group.scale * group.scale
            found["margin"] = np.where(reached > 0, (reached - second) / reached, np.nan)
            top = np.maximum(bound, reached)
            found["upper_bound"] = top * group.scale * group.scale
        # in normalised units: in N^2 the values over- or underflow beyond ~1e154 or ~1e-154 N
        found["gap"] = relative_gap(top, reached)
        # a bound below a feasible point means a numerical breakdown: never a certificate
        found["broken"] = reached > bound * (1 + 1e-9) + 1e-300
        if every:
            columns = found
        else:
            columns = _empty_columns(s, n, d) if columns is None else columns
            for name, values in found.items():
                columns[name][group.index] = values
    if state is not None:
        state.samples += s
    if columns is None:     # no group with a compensating force possible
        columns = _empty_columns(s, n, d)
    gap, broken = columns["gap"], columns["broken"]
    certified = (gap <= CERTIFIED_GAP) & ~broken
    return Decomposition(method="ifdt", forces=forces, compensating=columns["compensating"], status=columns["status"],
                         iterations=columns["iterations"], solve_us=columns["solve_us"],
                         diagnostics={"upper_bound": columns["upper_bound"], "gap": gap, "certified": certified,
                                      "runner_up": columns["runner_up"], "margin": columns["margin"],
                                      "switch": columns["switch"], "nodes": columns["nodes"]})


def _empty_columns(s: int, n: int, d: int) -> dict[str, np.ndarray]:
    """solve_ifdt's columns for s samples where no group has decomposed them: f_c = 0 with a bound
    of 0 (what a sample whose basis is empty has), no runner-up."""
    return {"compensating": np.zeros((s, n, d)), "status": np.full(s, "ok", dtype=object),
            "iterations": np.zeros(s, dtype=np.int64), "solve_us": np.zeros(s), "upper_bound": np.zeros(s),
            "gap": np.zeros(s), "broken": np.zeros(s, dtype=bool), "nodes": np.zeros(s, dtype=np.int64),
            "runner_up": np.full(s, np.nan), "margin": np.full(s, np.nan), "switch": np.zeros(s, dtype=bool)}
