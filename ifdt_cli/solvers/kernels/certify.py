"""Certification of the samples the root relaxation left open, entirely in compiled code
(certify_open): follow the previous optimum, certify it with tangent cuts, then with cones (first
as directed cuts), else ascents from several starts and branch and bound.

A certificate of one sample, fitted to the next one's KKT multipliers (rescale), usually still
holds there. The math: docs/design.md, section 6.5; the order of the steps: section 6.8.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .cuts import CONES, CUTS, cone_constraints, cones_from_cuts, directed_cuts, in_cones, tangent_cuts, tangent_planes
from .local import (ASCENT_ROUNDS, NO_POLISH, POOL, ascend, contact_terms, follow, kkt_multipliers, live_contacts_of,
                    ray_point, remember, start_points)
from .store import (NONE, PRUNE_SHARE, Bounding, carried_bound, closes, constraint_store, load_node, node_bound,
                    repair_carried)
from .tree import EARLY_BUDGET, EARLY_NODES, branch_and_bound
from .zero import zero_proof

#: the cut certificate's path: its barrier weight cold and warm (from the previous sample) and the
#: factor it falls by at each return to the path; the root's 0.01 stalls with indefinite cuts
#: (see docs/performance.md, Certificates: kept)
CERT_TAU_COLD, CERT_TAU_WARM, CERT_TAU_FACTOR = 0.1, 1e-3, 0.1
#: Newton steps of that path at most: it certifies within these or hardly ever later
CERT_STEPS = 15
#: the cone certificate's path: barrier weight cold and warm, its factor and the steps at most
#: (see docs/performance.md, Certificates: kept)
CONE_TAU_COLD, CONE_TAU_WARM, CONE_TAU_FACTOR, CONE_STEPS = 1.0, 1e-4, 0.3, 40
#: after the cones fail on a sample, the next CONE_RETRY with the same balls touched try only the
#: directed cuts (see docs/performance.md, Certificates: kept)
CONE_RETRY = 3
#: where the first tree does not close, the next two get at most this many nodes each, the last
#: the rest of the budget (see docs/performance.md, Branch and bound: kept)
RESTART_NODES = np.int64(768)
#: a certificate's path stops once it proves that its constraints cannot close (gives_up); an
#: np.bool_, not a literal True, so that every call compiles for one signature
GIVE_UP = np.bool_(True)
#: a certificate's path that starts from the multipliers it is given (np.bool_, as GIVE_UP)
WARM = np.bool_(True)
#: the tangent cuts' carried certificate is repaired where M - I is indefinite (store.repair_carried;
#: np.bool_, as GIVE_UP): not the directed cuts', where it proves too few (see docs/performance.md,
#: Certificates: kept)
REPAIR, NO_REPAIR = np.bool_(True), np.bool_(False)


@njit(cache=True, error_model="numpy")
def gives_up(value, gap, give_up):
    """The value above which a certificate's path for a point of squared length value stops,
    at any return to the central path (split_above of shor.solve_sample): there phi - nu tau <=
    phi* (nu the barrier's parameter), so where phi less twice that is still above the largest bound
    that proves the point within the relative gap (closes), no multipliers of these constraints
    prove it. Returns value / (1 - gap), or inf (never stop) where give_up is False (see
    docs/performance.md, Certificates: kept).
    """
    return value / (1.0 - gap) if give_up else np.inf


@njit(cache=True, error_model="numpy")
def rescale(blocks, forces, z, store, count, owner, mu):
    """Fit a certificate of an earlier sample (for the same constraints) to the local maximum z.

    Constraint k >= N (a cut or a cone's) is a product with the tangent half-space t_i of its ball
    i = owner[k] at z, so at z its gradient is parallel to ball i's own, v_i: mu is a dual optimum
    exactly where, along each touched ball's v_i, the multipliers' gradients sum to this sample's
    KKT multiplier lambda_i times v_i. Each ball's multipliers, those of its cuts and cones
    included, are scaled together to that (a cone scaled stays a cone); the untouched balls' are
    set to 0.

    Parameters
    ----------
    blocks, forces : ndarray
        The sample: blocks (N, d, m), forces (N, d).
    z : (m,) ndarray
        The local maximum.
    store : Store
        The constraints; the first count are used.
    count : int
    owner : (K,) int ndarray
        The ball of each constraint k >= N.
    mu : (K,) ndarray
        The earlier certificate; scaled in place.

    Returns
    -------
    bool
        False where z has no positive multipliers (mu is then not a certificate).
    """
    factor, sign, rank, lin = store.factor, store.sign, store.rank, store.lin
    n, d, m = blocks.shape
    g = np.empty(n)
    v = np.empty((n, m))
    contact_terms(blocks, forces, z, g, v)
    active = np.zeros(n, dtype=np.bool_)
    for k in range(n, count):
        active[owner[k]] = True
    lam = np.zeros(n)
    if not kkt_multipliers(v, z, active, lam):
        return False
    gradient = np.empty(m)
    for i in range(n):
        if not active[i]:
            mu[i] = 0.0
            continue
        size = 0.0
        for p in range(m):
            size += v[i, p] ** 2
        # the multipliers' sum along v_i: mu_i v_i + sum_k mu_k (2 G_k z - c_k), each parallel to v_i
        share = mu[i] * size
        for k in range(n, count):
            if owner[k] != i or mu[k] == 0.0:
                continue
            for p in range(m):
                gradient[p] = -lin[k, p]
            for r in range(rank[k]):
                fz = 0.0
                for p in range(m):
                    fz += factor[k, p, r] * z[p]
                for p in range(m):
                    gradient[p] += 2.0 * sign[k, r] * fz * factor[k, p, r]
            for p in range(m):
                share += mu[k] * gradient[p] * v[i, p]
        if not (lam[i] > 0.0 and share > 0.0):
            return False
        scale = lam[i] * size / share
        mu[i] *= scale
        for k in range(n, count):
            if owner[k] == i:
                mu[k] *= scale
    return True


@njit(cache=True, error_model="numpy")
def certificate_bound(blocks, forces, live, store, count, mu, settings, z, owner, repair):
    """A certificate's bound over its first count constraints: the carried multipliers' own where
    they already prove settings.prune_below (settings.warm; where repair, after
    store.repair_carried at the local maximum z (m,), owner (K,) the ball of each cut), else the
    node path's from mu.

    Returns
    -------
    bound : float
        Normalised; inf where the path broke down.
    carried : bool
        Whether the carried multipliers gave it (mu unchanged by a path).
    """
    if settings.warm and repair:
        phi = repair_carried(store, count, owner, blocks, forces, z, mu, settings.prune_below)
        if phi <= settings.prune_below:
            return phi, True
    if settings.warm:
        phi = carried_bound(store, count, live, mu)
        if phi <= settings.prune_below:
            return phi, True
    m = blocks.shape[2]
    y = np.empty(m)
    candidate = np.empty(m)
    bound, _ = node_bound(store, count, mu, y, blocks, forces, candidate, settings)
    return bound, False


@njit(cache=True, error_model="numpy")
def cut_certificate(blocks, forces, live, z, value, cuts, ncut, pairs, mu, reuse, gap, give_up, repair=NO_REPAIR):
    """A bound on |z'|^2 that proves the local maximum z globally optimal where the
    Shor relaxation with the tangent cuts at z is tight: its dual over the contacts and the cuts.

    Parameters
    ----------
    blocks, forces, live : ndarray
        The sample's blocks (N, d, m), forces (N, d) and live contacts (N,) bool.
    z : (m,) ndarray
        The local maximum, of squared length value.
    value : float
    cuts : tuple of ndarray
        The cuts at z (cuts.tangent_cuts): factors (C, m, 2), linear terms (C, m), constants (C,).
    ncut : int
        How many of them.
    pairs : (C, 2) int ndarray
        Their (ball, other) pairs.
    mu : (N + C,) ndarray
        Where reuse, the previous sample's certificate for the same cuts: fitted to z (rescale) it
        often still holds (one Cholesky factorisation), else the path starts warm from it. Filled
        with the multipliers of the bound returned.
    reuse : bool
    gap : float
        The certificate's relative gap.
    give_up, repair : bool
        Whether the path stops once it proves that its cuts cannot certify z (gives_up); whether a
        carried mu that leaves M - I indefinite is repaired first (store.repair_carried; by default
        not).

    Returns
    -------
    float
        The bound (normalised; inf where the path broke down).
    """
    n, d, m = blocks.shape
    count = n + ncut
    store = constraint_store(count, m, d)
    load_node(blocks, forces, live, cuts, ncut, np.zeros((0, m)), np.zeros(0), np.zeros(0), NONE, store)
    target = value * (1.0 + PRUNE_SHARE * gap)
    owner = np.full(count, -1, dtype=np.int64)
    for c in range(ncut):
        owner[n + c] = pairs[c, 0]
    warm = reuse and rescale(blocks, forces, z, store, count, owner, mu)
    settings = Bounding(target, warm, CERT_TAU_WARM, CERT_TAU_COLD, CERT_STEPS, gives_up(value, gap, give_up),
                        CERT_TAU_FACTOR, True, np.inf)
    bound, _ = certificate_bound(blocks, forces, live, store, count, mu, settings, z, owner, repair)
    return bound


@njit(cache=True, error_model="numpy")
def cone_certificate(blocks, forces, live, z, value, mu, reuse, gap, give_up):
    """A bound on |z'|^2 from the Shor dual with the SOC-RLT cones at z
    (cuts.cone_constraints), for where the tangent cuts do not prove z.

    Parameters
    ----------
    blocks, forces, live, z, value
        As for cut_certificate: the sample and its local maximum.
    mu : (N + CONES (d + 1),) ndarray
        Where reuse (the same balls touched), the previous sample's multipliers: fitted to z first
        (rescale), else the path (with the cones' barrier -log(lam^2 - |w|^2)) starts warm from
        them. Filled with the multipliers of the bound returned.
    reuse : bool
    gap : float
        The certificate's relative gap.
    give_up : bool
        As for cut_certificate.

    Returns
    -------
    float
        The bound (normalised; inf where the path broke down).
    """
    n, d, m = blocks.shape
    capacity = n + CONES * (d + 1)
    store = constraint_store(capacity, m, d)
    cones = store.cones
    owner = np.full(capacity, -1, dtype=np.int64)
    count = cone_constraints(blocks, forces, live, z, store, owner)
    target = value * (1.0 + PRUNE_SHARE * gap)
    warm = reuse and rescale(blocks, forces, z, store, count, owner, mu) and in_cones(mu, cones, count)
    settings = Bounding(target, warm, CONE_TAU_WARM, CONE_TAU_COLD, CONE_STEPS, gives_up(value, gap, give_up),
                        CONE_TAU_FACTOR, False, np.inf)
    bound, carried = certificate_bound(blocks, forces, live, store, count, mu, settings, z, owner, NO_REPAIR)
    return bound if carried or in_cones(mu, cones, count) else np.inf


@njit(cache=True, error_model="numpy")
def directed_certificate(blocks, forces, live, z, value, cone_mu, work, gap):
    """The certificate with the cones of cone_mu as directed cuts at z
    (cuts.directed_cuts, then cut_certificate warm from their multipliers); where it proves z,
    cone_mu (N + CONES (d + 1),) gets its multipliers as cones. blocks (N, d, m), forces (N, d),
    live (N,), z (m,) of squared length value; work: the cuts' store, pairs, directions and
    multipliers; gap the certificate's relative gap. Returns the bound (normalised).
    """
    cut_factor, cut_lin, cut_const, pairs, directions, mu = work
    pieces, count = directed_cuts(blocks, forces, live, z, cone_mu, cut_factor, cut_lin, cut_const, pairs, directions,
                                  mu)
    proof = cut_certificate(blocks, forces, live, z, value, (cut_factor, cut_lin, cut_const), count, pairs, mu,
                            WARM, gap, GIVE_UP)
    if closes(proof, value, gap):
        cones_from_cuts(forces, pairs, pieces, count, directions, mu, cone_mu)
    return proof


# nogil: the chunks of one log may run in threads at once (pipeline.py)
@njit(cache=True, error_model="numpy", nogil=True)
def certify_open(blocks, forces, open_index, carry, root_bound, root_candidate, nodes, gap, state=None):
    """Certify the open samples of one group, in order (docs/design.md, section 6.5).

    Each sample first follows the previous optimum (local.follow) and tries the certificate with the
    tangent cuts there (cut_certificate), then the one with the cones (first where the previous
    sample was proven by them): the previous cones as directed cuts (directed_certificate), then the
    full cone path (cone_certificate; not for CONE_RETRY samples after it failed); where none
    closes, a full search: local ascents from every carried maximum (or the root's candidate and a
    spread of directions), then branch and bound (tree.branch_and_bound).

    Parameters
    ----------
    blocks : (N, d, m) ndarray
        The group's blocks A_i (normalised null-space coordinates).
    forces : (S, N, d) ndarray
        The group's normalised forces.
    open_index : (K,) int ndarray
        The samples to work on, in order.
    carry : (K,) bool ndarray
        True where an open sample continues the trial of the previous open one (no gap in the data
        since): that one's local maxima and certificate are carried over.
    root_bound : (S,) ndarray
        The root relaxation's bounds on |z|^2.
    root_candidate : (S, m) ndarray
        The root relaxation's feasible candidates.
    nodes : int
        Node relaxations per sample at most.
    gap : float
        The certificate's relative gap.
    state : tuple, optional
        What one call carries to the next that continues the same samples (open_state), updated
        here; None for a first call.

    Returns
    -------
    z : (K, m) ndarray
        The best point of each open sample.
    bound : (K,) ndarray
        Its proven bound on |z|^2 (normalised).
    nodes : (K,) int ndarray
        Nodes spent.
    kkt : (K,) bool ndarray
        True where z is a verified KKT point (a certificate closed at the local maximum the follow
        or ascent reached; not tracked through a tree).
    """
    n, d, m = blocks.shape
    k_open = open_index.shape[0]
    out_z = np.zeros((k_open, m))
    out_bound = np.zeros(k_open)
    out_nodes = np.zeros(k_open, dtype=np.int64)
    out_kkt = np.zeros(k_open, dtype=np.bool_)
    if state is None:
        state = open_state(n, d, m)
    (pool, fresh, point, cut_factor, cut_lin, cut_const, pairs, last_pairs, cut_mu, cone_mu, directed, touched,
     cone_touched, offset, normal, counters) = state
    live = live_contacts_of(blocks)
    pool_size, last_ncut, cone_skip = counters[0], counters[1], counters[4]
    cone_ready = counters[2] != 0    # cone_mu holds a certificate of the previous sample for cone_touched
    by_cones = counters[3] != 0      # the previous sample was proven by the cones
    for k in range(k_open):
        s = open_index[k]
        f = forces[s]
        carried = carry[k] and pool_size > 0
        # first the previous sample's optimum, polished on this one, and the cuts at it: where
        # those certify it (most samples of a trial), no other start and no tree is needed
        best = pool[0].copy() if carried else root_candidate[s].copy()
        best_value, kkt = follow(blocks, f, live, best, ASCENT_ROUNDS) if carried \
            else ascend(blocks, f, live, best, ASCENT_ROUNDS)
        bound = root_bound[s]
        # the cones cost more than the cuts: they come first only after a sample they proved
        cones_first = carry[k] and by_cones
        for stage in range(2 if best_value > 0.0 else 0):
            if closes(bound, best_value, gap):
                break
            if (stage == 0) != cones_first:
                ncut = tangent_cuts(blocks, f, live, best, cut_factor, cut_lin, cut_const, pairs)
                reuse = carry[k] and ncut == last_ncut and np.all(pairs[:ncut] == last_pairs[:ncut])
                bound = min(bound, cut_certificate(blocks, f, live, best, best_value, (cut_factor, cut_lin, cut_const),
                                                   ncut, pairs, cut_mu, reuse, gap, GIVE_UP, REPAIR))
                last_ncut = ncut if np.all(np.isfinite(cut_mu[:n + ncut])) else -1
                last_pairs[:ncut] = pairs[:ncut]
                by_cones = False
            else:
                tangent_planes(blocks, f, live, best, touched, offset, normal)
                same = carry[k] and np.all(touched == cone_touched)
                reuse = same and cone_ready
                # after the cones failed, the next CONE_RETRY samples try only the cheap directed cuts
                skip = same and cone_skip > 0
                if skip:
                    cone_skip -= 1
                if skip and not reuse:
                    continue
                # first the previous cones as cuts in their directions (a smaller dual)
                proof = directed_certificate(blocks, f, live, best, best_value, cone_mu, directed, gap) if reuse \
                    else np.inf
                proven = closes(proof, best_value, gap)
                if skip and not proven:
                    bound = min(bound, proof)
                    continue
                if not proven:
                    proof = min(proof, cone_certificate(blocks, f, live, best, best_value, cone_mu, reuse, gap,
                                                        GIVE_UP))
                    proven = closes(proof, best_value, gap)
                cone_skip = 0 if proven else (cone_skip if skip else CONE_RETRY)
                bound = min(bound, proof)
                cone_touched[:] = touched
                cone_ready = np.isfinite(proof) and np.all(np.isfinite(cone_mu))
                by_cones = proven
                if not proven:
                    break   # the cones hold every tangent cut (all pairs fit in CONES on 4 pads): so do the cuts
        if closes(bound, best_value, gap):
            pool[0] = best
            pool_size = max(pool_size, 1)
            out_z[k] = best
            out_bound[k] = max(bound, best_value)
            out_kkt[k] = kkt
            continue
        # the full search: ascents from the other carried maxima (or from the root's candidate
        # and a spread of directions), then branch and bound. With carried maxima the root's
        # candidate adds nothing (see docs/performance.md, Following and basins: kept)
        # counts start as np.int64, not as a literal 0, so that every kernel they reach compiles once
        fresh_size = remember(fresh, np.int64(0), best, best_value) if best_value > 0.0 else np.int64(0)
        starts = pool[1:pool_size].copy() if carried else start_points(blocks, f, n + 2 * m)
        for j in range(0 if carried else -1, starts.shape[0]):
            if j < 0:
                point[:] = root_candidate[s]
                value, _ = ascend(blocks, f, live, point, ASCENT_ROUNDS)
            elif carried:
                # the other carried maxima only seed the tree's incumbents: one that Newton does
                # not follow is taken as its boundary point, not polished (see
                # docs/performance.md, Following and basins: kept)
                point[:] = starts[j]
                value, _ = follow(blocks, f, live, point, NO_POLISH)
            else:
                ray_point(blocks, f, starts[j], point)
                value, _ = ascend(blocks, f, live, point, ASCENT_ROUNDS)
            if value > 0.0:
                fresh_size = remember(fresh, fresh_size, point, value)
            if value > best_value:
                best_value = value
                for p in range(m):
                    best[p] = point[p]
        spent = 0
        if best_value == 0.0 and not closes(bound, best_value, gap):
            # no ascent found a positive point: where f_c = 0 is the only one, a tree would never
            # close (its bound tends to 0 only in the limit), and this proof costs a few us
            bound = min(bound, zero_proof(blocks, f))
        if not closes(bound, best_value, gap):
            best_value, bound, spent, fresh_size = branch_and_bound(blocks, f, best, best_value, bound,
                                                                    min((nodes + 1) // 2, EARLY_BUDGET), gap,
                                                                    fresh, fresh_size, EARLY_NODES)
            # the early cuts can shape a tree that does not close (its incumbent found late, its
            # slabs cut around a poorer point), and whether a tree closes soon depends on its search
            # radius and its early cuts in no monotone way: the rest of the budget goes to trees that
            # differ in both, in turn, each starting from the best point so far (see
            # docs/performance.md, Branch and bound: kept)
            for turn in range(3):
                if closes(bound, best_value, gap) or nodes <= spent:
                    break
                budget = nodes - spent if turn == 2 else min(nodes - spent, RESTART_NODES)
                # without early cuts and its radius from its own root (np.inf), then with them and
                # the radius from the bound proven so far, then with them from its own root
                given = bound if turn == 1 else np.inf
                early = np.int64(0) if turn == 0 else EARLY_NODES
                best_value, again, more, fresh_size = branch_and_bound(blocks, f, best, best_value, given, budget, gap,
                                                                       fresh, fresh_size, early)
                bound, spent = min(bound, again), spent + more
        pool_size = fresh_size
        for j in range(fresh_size):
            for p in range(m):
                pool[j, p] = fresh[j, p]
        out_z[k] = best
        out_bound[k] = max(bound, best_value)
        out_nodes[k] = spent
    counters[0] = pool_size
    counters[1] = last_ncut
    counters[2] = 1 if cone_ready else 0
    counters[3] = 1 if by_cones else 0
    counters[4] = cone_skip
    return out_z, out_bound, out_nodes, out_kkt


@njit(cache=True, error_model="numpy")
def open_state(n, d, m):
    """What certify_open carries from sample to sample, for N contacts in d dimensions and an
    m-dimensional null space: the carried local maxima, the last certificates' multipliers and
    the balls they touched, its work arrays, and counters (carried maxima, last cut count, cones
    ready, proven by cones, cone retries left)."""
    directed = (np.zeros((CONES + n, m, 2)), np.zeros((CONES + n, m)), np.zeros(CONES + n),
                np.zeros((CONES + n, 2), dtype=np.int64), np.zeros((CONES, d)), np.zeros(n + CONES + n))
    counters = np.zeros(5, dtype=np.int64)
    counters[1] = -1
    return (np.zeros((POOL, m)), np.zeros((POOL, m)), np.empty(m), np.zeros((CUTS, m, 2)), np.zeros((CUTS, m)),
            np.zeros(CUTS), np.zeros((CUTS, 2), dtype=np.int64), np.zeros((CUTS, 2), dtype=np.int64),
            np.zeros(n + CUTS), np.zeros(n + CONES * (d + 1)), directed, np.zeros(n, dtype=np.bool_),
            np.zeros(n, dtype=np.bool_), np.zeros(n), np.zeros((n, m)), counters)
