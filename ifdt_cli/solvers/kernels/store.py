"""The constraint store of a node or certificate, and its Shor bound by the barrier path.

A store holds the constraints g_k(z) = z^T G_k z - c_k . z + e_k <= 0 of one dual: the contacts,
then cuts, cones or slabs, each G_k by its signed rank factors, so the barrier Hessian costs
O(rank^2 m) per pair. Every bound is the dual function at valid multipliers where M - I is
positive definite, so it is valid whatever found them. The math: docs/design.md, section 6.5.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from .linalg import cho_solve, cholesky, symmetric_eigen
from .local import contact_terms, ray_point
from .settings import FLOOR, POLISH_BELOW
from .shor import Dual, Path, cone_slack, solve_sample, workspace

#: a node's bound is needed to well within the certificate's gap (1e-6), not to the root's 1e-10
NODE_PATH_GAP = 1e-7
#: Newton steps per node at most
NODE_STEPS = 60
#: a node's barrier weight starts here, below the root's 0.1 (see docs/performance.md, Branch and bound: kept)
NODE_TAU_START = 0.02
#: and falls by this at each return to the central path, not by the root's 0.01: with slabs the
#: faster schedule leaves the path and stalls well above the node's bound (see docs/performance.md,
#: Branch and bound: kept)
NODE_TAU_FACTOR = 0.1
#: a node is closed once its bound is within this share of the certificate's gap above the best
#: point: the largest closed bound then still certifies
PRUNE_SHARE = 0.5
#: the tangent cuts' multipliers at the start of a cold path (their G_k are indefinite)
CUT_START = 0.03
#: the cones' multiplier lam at the start of a cold path (see docs/performance.md, Certificates: kept)
CONE_START = 0.3
#: a path back on the central path at a barrier weight <= SPLIT_TAU whose bound, less twice the
#: barrier's gap, is above its target cannot reach it (see docs/performance.md, Branch and bound: kept)
SPLIT_TAU = 2e-4
#: a warm start raises every multiplier to this share of the largest (off the barrier's wall)
WARM_FLOOR = 1e-3
#: repair_carried: rounds at most, the eigenvalues of M - I below REPAIR_NEAR that it lifts, and
#: the steps it tries along its direction (see docs/performance.md, Certificates: kept)
REPAIR_ROUNDS, REPAIR_NEAR, REPAIR_STEPS = 3, 0.02, (1.0, 0.5, 0.25, 0.1, 0.05, 0.02)
#: below -REPAIR_DEEPEST (the smallest eigenvalue of M - I at the carried certificate) a repair
#: mostly fails: 23 of 289 on `dyad human n0.1`, against 228 of 271 above it on two dyads (see
#: docs/performance.md, Certificates: kept)
REPAIR_DEEPEST = 0.01
#: a cut whose slope at z is below this share of the largest counts as free (the products of two
#: touched balls' tangents: 0 at z up to the rounding of the touch)
REPAIR_FREE = 1e-6
#: no cuts or no slabs for load_node: an np.int64, as every count passed there (a literal 0 would
#: compile a signature of its own)
NONE = np.int64(0)

#: room for K constraints (constraint_store): factor (K, m, R), sign (K, R), rank (K,) the signed
#: rank factors of G_k; lin (K, m) c_k; const (K,) e_k; live (K,) bool; cones (K,) int, -1 for a
#: plain multiplier (shor.solve_sample)
Store = namedtuple("Store", ["factor", "sign", "rank", "lin", "const", "live", "cones"])
#: how node_bound runs the path: prune_below (stop once the bound is at or below it), warm (from
#: the given multipliers), tau_warm, tau_cold (the barrier weight's start either way), steps,
#: split_above, tau_factor, polish (try the dual polish), split_tau (shor.solve_sample)
Bounding = namedtuple("Bounding", ["prune_below", "warm", "tau_warm", "tau_cold", "steps", "split_above",
                                   "tau_factor", "polish", "split_tau"])


@njit(cache=True, error_model="numpy")
def node_settings(prune_below, split_above):
    """How a node of the tree is bounded (Bounding): cold, NODE_STEPS from NODE_TAU_START, polished.

    Parameters
    ----------
    prune_below : float
        The path stops once its bound is at or below this (-inf: never).
    split_above : float
        The path stops once it provably cannot get below this (inf: never).
    """
    return Bounding(prune_below, False, NODE_TAU_START, NODE_TAU_START, NODE_STEPS, split_above, NODE_TAU_FACTOR, True,
                    SPLIT_TAU)


@njit(cache=True, error_model="numpy")
def closes(bound, value, gap):
    """Whether a bound proves value within the relative gap (an infinite bound never does)."""
    return np.isfinite(bound) and bound - value <= gap * max(bound, 1e-12)


@njit(cache=True, error_model="numpy")
def factor_shifted(store, count, mu, shifted, low):
    """M - I = sum_k mu_k G_k - I over the first count constraints of store (Store) at the
    multipliers mu (K,), into shifted (m, m), and its Cholesky factor into low (m, m).

    Returns
    -------
    bool
        Whether M - I is positive definite.
    """
    factor, sign, rank = store.factor, store.sign, store.rank
    m = shifted.shape[0]
    for p in range(m):
        for q in range(m):
            shifted[p, q] = -1.0 if p == q else 0.0
    for k in range(count):
        if mu[k] == 0.0:
            continue
        for r in range(rank[k]):
            for p in range(m):
                fp = mu[k] * sign[k, r] * factor[k, p, r]
                for q in range(m):
                    shifted[p, q] += fp * factor[k, q, r]
    return cholesky(shifted, low)


@njit(cache=True, error_model="numpy")
def constraint_store(count, m, d):
    """Room for count constraints in m dimensions of contacts with d force coordinates (Store):
    rank factors of width max(d, 2) (a contact's d, a cut's 2), no cones."""
    width = max(d, 2)
    return Store(np.zeros((count, m, width)), np.ones((count, width)), np.zeros(count, dtype=np.int64),
                 np.zeros((count, m)), np.zeros(count), np.zeros(count, dtype=np.bool_),
                 np.full(count, -1, dtype=np.int64))


@njit(cache=True, error_model="numpy")
def load_node(blocks, forces, live_contacts, cuts, ncut, slab_dir, slab_lo, slab_hi, nslab, store):
    """Fill store (Store) with a node's constraints: the contacts, the sample's cuts, then the node's
    slabs lo_j <= dir_j . z <= hi_j.

    Parameters
    ----------
    blocks : (N, d, m) ndarray
        The contacts' blocks A_i (normalised null-space coordinates).
    forces : (N, d) ndarray
        The sample's normalised forces.
    live_contacts : (N,) bool ndarray
        Contacts that constrain z (live_contacts_of).
    cuts : tuple of ndarray
        The cuts' factors (C, m, 2), linear terms (C, m) and constants (C,) (cuts.tangent_cuts).
    ncut : int
        How many of them.
    slab_dir, slab_lo, slab_hi : ndarray
        The slabs' unit directions (L, m) and ends (L,); nslab of them are used.
    store : Store
        Filled in place (its cones are left as they are).

    Returns
    -------
    int
        The count of constraints, N + ncut + nslab.
    """
    factor, sign, rank, lin, const, live = store.factor, store.sign, store.rank, store.lin, store.const, store.live
    n, d, m = blocks.shape
    cut_factor, cut_lin, cut_const = cuts
    for i in range(n):
        rank[i] = d
        live[i] = live_contacts[i]
        const[i] = 0.0
        for p in range(m):
            s = 0.0
            for a in range(d):
                factor[i, p, a] = blocks[i, a, p]
                s += blocks[i, a, p] * forces[i, a]
            lin[i, p] = s
        for a in range(factor.shape[2]):
            sign[i, a] = 1.0
    for j in range(ncut):
        k = n + j
        rank[k] = 2
        live[k] = True
        const[k] = cut_const[j]
        sign[k, 0], sign[k, 1] = 1.0, -1.0
        for p in range(m):
            factor[k, p, 0] = cut_factor[j, p, 0]
            factor[k, p, 1] = cut_factor[j, p, 1]
            lin[k, p] = cut_lin[j, p]
    for j in range(nslab):
        k = n + ncut + j
        rank[k] = 1
        live[k] = True
        const[k] = slab_lo[j] * slab_hi[j]
        sign[k, 0] = 1.0
        for p in range(m):
            factor[k, p, 0] = slab_dir[j, p]
            for a in range(1, factor.shape[2]):
                factor[k, p, a] = 0.0
            lin[k, p] = (slab_lo[j] + slab_hi[j]) * slab_dir[j, p]
    return n + ncut + nslab


@njit(cache=True, error_model="numpy")
def node_bound(store, count, mu, y, blocks, forces, candidate, settings):
    """The Shor bound of a node or certificate by the barrier path of shor.py (log det barrier,
    dual polish, corner snap), stopped early once below settings.prune_below.

    The path starts at mu = 2 (M - I = I + 2 sum of the slabs' v v^T, as the contacts' G_i sum to
    the identity), the cuts' multipliers at CUT_START (their G_k are indefinite) lowered until
    M - I is positive definite, every cone at (CONE_START, 0, ..., 0), at barrier weight
    settings.tau_cold; where settings.warm, from the given mu at tau_warm instead (where M - I is
    positive definite there).

    Parameters
    ----------
    store : Store
        The constraints; the first count are used.
    count : int
        How many.
    mu : (K,) ndarray
        The multipliers: read where warm, filled with the path's final ones.
    y : (m,) ndarray
        Filled with the Lagrangian's maximiser.
    blocks : (N, d, m) ndarray
        The contacts' blocks.
    forces : (N, d) ndarray
        The sample's normalised forces.
    candidate : (m,) ndarray
        Filled with y's boundary point (local.ray_point), a feasible point.
    settings : Bounding
        How the path runs.

    Returns
    -------
    bound : float
        A proven bound on |z|^2 over the node (inf where the path broke down).
    value : float
        The candidate's squared length.
    """
    factor, sign, rank, lin, const, live = store.factor, store.sign, store.rank, store.lin, store.const, store.live
    m = y.shape[0]
    prune_below, warm, tau_warm, tau_cold, steps, split_above, tau_factor, polish, split_tau = settings
    shape = store.cones[:count]
    gram = np.zeros((count, m, m))
    mus = np.empty(count)
    for k in range(count):
        mus[k] = 2.0 if shape[k] < 0 else (CONE_START if shape[k] == k else 0.0)
        for r in range(rank[k]):
            if sign[k, r] < 0.0 and shape[k] < 0:
                mus[k] = CUT_START
            for p in range(m):
                for q in range(m):
                    gram[k, p, q] += sign[k, r] * factor[k, p, r] * factor[k, q, r]
    shifted = np.empty((m, m))
    low = np.empty((m, m))
    if warm:
        # a multiplier at (nearly) zero sits on the barrier's wall, where the path stalls
        top = 0.0
        for k in range(count):
            if shape[k] < 0 or shape[k] == k:
                top = max(top, mu[k])
        for k in range(count):
            if shape[k] < 0:
                mu[k] = max(mu[k], WARM_FLOOR * top)
            elif shape[k] == k:    # strictly inside its cone
                mu[k] = max(mu[k], np.sqrt(max(mu[k] ** 2 - cone_slack(mu, shape, k), 0.0)) * (1.0 + WARM_FLOOR)
                            + WARM_FLOOR * top)
        warm = top > 0.0 and factor_shifted(store, count, mu, shifted, low)
    tau_start = tau_warm
    if warm:
        for k in range(count):
            mus[k] = mu[k]
    else:
        tau_start = tau_cold
        for _ in range(8):
            if factor_shifted(store, count, mus, shifted, low):
                break
            for k in range(count):
                if rank[k] == 2 and sign[k, 1] < 0.0:
                    mus[k] *= 0.1
    dual = Dual(gram[:count], factor[:count], sign[:count], rank[:count], lin[:count], const[:count], live[:count],
                shape)
    path = Path(steps, NODE_PATH_GAP, FLOOR, tau_factor, tau_start, POLISH_BELOW if polish else 0.0, True,
                prune_below, True, split_above, split_tau)
    phi, _ = solve_sample(dual, path, mus, y, workspace(count, m))
    for k in range(count):
        mu[k] = mus[k]
    return phi, ray_point(blocks, forces, y, candidate)


@njit(cache=True, error_model="numpy")
def bound_at(store, count, mu):
    """The dual function phi(mu) of the first count constraints of store (Store) at the
    multipliers mu (K,), without a Newton step.

    Returns
    -------
    phi : float
        The bound; inf where M - I is not positive definite.
    lowest : float
        Where phi is inf, the smallest eigenvalue of M - I (0 where it overflowed); else 0.
    """
    lin, const = store.lin, store.const
    m = lin.shape[1]
    shifted = np.empty((m, m))
    low = np.empty((m, m))
    if not factor_shifted(store, count, mu, shifted, low):
        factor_shifted(store, count, mu, shifted, low)   # shifted = M - I again
        if not np.all(np.isfinite(shifted)):
            return np.inf, 0.0   # overflowed multipliers: not definite, and no shift to suggest
        return np.inf, symmetric_eigen(shifted, low)[0]
    b = np.zeros(m)
    for k in range(count):
        for p in range(m):
            b[p] += mu[k] * lin[k, p]
    y = np.empty(m)
    cho_solve(low, b, y)
    phi = 0.0
    for p in range(m):
        phi += b[p] * y[p]
    shift = 0.0
    for k in range(count):
        shift += mu[k] * const[k]
    return 0.25 * phi - shift, 0.0


@njit(cache=True, error_model="numpy")
def carried_bound(store, count, live, mu):
    """phi at a certificate mu (K,) carried from the previous sample (fitted by certify.rescale),
    for the first count constraints of store (Store); where M - I is not positive definite there
    (mostly so), the multipliers of the live contacts (live (N,)), whose G_i sum to I, are raised
    past its smallest eigenvalue, so that mu is a warm start for the path either way.

    Returns
    -------
    float
        phi, inf where M - I was not positive definite.
    """
    phi, lowest = bound_at(store, count, mu)
    if not np.isfinite(phi):
        for i in range(live.shape[0]):
            if live[i]:
                mu[i] += 1e-3 - 1.5 * lowest
    return phi


@njit(cache=True, error_model="numpy")
def repair_carried(store, count, owner, blocks, forces, z, mu, prune_below):
    """phi at a carried certificate mu (K,) of tangent cuts at the local maximum z (m,), fitted
    by certify.rescale, where it proves prune_below; where M - I is indefinite there, mu is first
    moved so that it stays a dual optimum at z while M - I gains along its least eigenvectors
    (unless its smallest eigenvalue is below -REPAIR_DEEPEST).

    Every cut is 0 at z and its gradient there is slope_k v_i (v_i the gradient of its ball
    i = owner[k]; 0 for a product of two touched balls' tangents): with the KKT multipliers fixed,
    the sum of slope_k mu_k over each ball's constraints (its contact's slope 1) keeps z the
    Lagrangian's maximiser, at phi = |z|^2, once M - I is positive definite. Each round moves
    each ball's weight to its constraint of the largest curvature per slope along the
    eigenvectors of M - I below REPAIR_NEAR, and raises the free products by theirs, with the
    longest of REPAIR_STEPS that lifts the smallest eigenvalue. phi is the dual function at
    multipliers >= 0 whatever they are, so the bound is valid however they were found.

    Parameters
    ----------
    store : Store
        The contacts, then the cuts; the first count are used.
    count : int
    owner : (K,) int ndarray
        The ball of each cut k >= N.
    blocks, forces : ndarray
        The sample: blocks (N, d, m), forces (N, d).
    z : (m,) ndarray
        The local maximum.
    mu : (K,) ndarray
        The carried certificate; replaced by the repaired one where that proves prune_below.
    prune_below : float
        The bound to prove.

    Returns
    -------
    float
        phi where it is at most prune_below, else inf (mu unchanged).
    """
    factor, sign, rank, lin = store.factor, store.sign, store.rank, store.lin
    n, d, m = blocks.shape
    trial = mu[:count].copy()
    shifted = np.empty((m, m))
    low = np.empty((m, m))
    if not factor_shifted(store, count, trial, shifted, low):
        vectors = np.empty((m, m))
        values = symmetric_eigen(shifted, vectors)
        if values[0] < -REPAIR_DEEPEST:
            return np.inf
        g = np.empty(n)
        v = np.empty((n, m))
        contact_terms(blocks, forces, z, g, v)
        slope = np.zeros(count)
        ball = np.empty(count, dtype=np.int64)
        top = 0.0
        for k in range(count):
            i = k if k < n else owner[k]
            ball[k] = i
            size = 0.0
            along = 0.0
            for p in range(m):
                size += v[i, p] ** 2
                along -= lin[k, p] * v[i, p]
            for r in range(rank[k]):
                fz = 0.0
                fv = 0.0
                for p in range(m):
                    fz += factor[k, p, r] * z[p]
                    fv += factor[k, p, r] * v[i, p]
                along += 2.0 * sign[k, r] * fz * fv
            slope[k] = along / size if size > 0.0 else 0.0
            top = max(top, abs(slope[k]))
        gain = np.empty(count)
        delta = np.empty(count)
        step = np.empty(count)
        definite = False
        for _ in range(REPAIR_ROUNDS):
            gain[:] = 0.0
            for a in range(m):
                if values[a] >= REPAIR_NEAR:
                    break
                weight = max(-values[a], 1e-3)
                for k in range(count):
                    curvature = 0.0
                    for r in range(rank[k]):
                        x = 0.0
                        for p in range(m):
                            x += factor[k, p, r] * vectors[p, a]
                        curvature += sign[k, r] * x * x
                    gain[k] += weight * curvature
            for k in range(count):
                delta[k] = max(gain[k], 0.0) if abs(slope[k]) <= REPAIR_FREE * top else 0.0
            for i in range(n):
                best = -1
                for k in range(count):
                    if ball[k] == i and slope[k] > REPAIR_FREE * top and (
                            best < 0 or gain[k] * slope[best] > gain[best] * slope[k]):
                        best = k
                for k in range(count):
                    if best >= 0 and k != best and ball[k] == i and slope[k] > REPAIR_FREE * top \
                            and gain[k] * slope[best] < gain[best] * slope[k]:
                        delta[k] -= trial[k]
                        delta[best] += trial[k] * slope[k] / slope[best]
            moved = False
            for t in REPAIR_STEPS:
                for k in range(count):
                    step[k] = max(trial[k] + t * delta[k], 0.0)
                definite = factor_shifted(store, count, step, shifted, low)
                if definite:
                    moved = True
                    break
                # the smallest eigenvalue rose where M - I less the old one is positive definite
                for p in range(m):
                    shifted[p, p] -= values[0]
                if cholesky(shifted, low):
                    for p in range(m):
                        shifted[p, p] += values[0]
                    moved = True
                    values = symmetric_eigen(shifted, vectors)
                    break
            if not moved:
                return np.inf
            trial[:] = step
            if definite:
                break
        if not definite:
            return np.inf
    phi, _ = bound_at(store, count, trial)
    if not phi <= prune_below:
        return np.inf
    mu[:count] = trial
    return phi
