"""Certification where the Shor relaxation is not tight, entirely in compiled code.

For every sample the root relaxation left open, one numba call runs, with no Python per node:

1. **Follow and certify.** The previous sample's optimum is followed to this one (Newton on the
   KKT system of the balls it touched, dropping one it has left, _follow), and the relaxation is solved again with valid
   cuts at that point (tangent_cuts: products of each touched ball's tangent half-space with the
   other balls' half-spaces c_j . z >= 0 and with each other, an RLT strengthening of the Shor
   relaxation). Where those make it tight, the point is proven globally optimal: most open
   samples of a dyad (measured: 81% of them; the root relaxation is tight on about a quarter of
   its samples). The certificate of one
   sample, fitted to the next one's KKT multipliers, usually still holds there (_rescale): then a
   sample costs one Cholesky factorisation.
2. **Certify with cones.** Where the cuts do not close (on a dyad: mostly where all four balls are
   touched), the products of each touched ball's tangent half-space with every other ball whole,
   as second-order cones of multipliers (SOC-RLT, cone_constraints), in the same dual with the
   cones' own barrier (kernel._solve_sample). They prove most of those samples (measured on a
   20 s dyad: nine in ten; 2.5% of its samples need a tree); their certificates are carried
   from sample to sample like the cuts', as plain cuts in the cones' directions first
   (directed_cuts: the same Lagrangian with 20 multipliers instead of 52), the full cone path
   only where those do not close (it finds new directions). The path of either certificate stops
   as soon as it proves that its constraints cannot close the gap (_gives_up).
3. **Incumbents.** Elsewhere: the previous sample's other local maxima, or on a cold start a
   spread of directions (each contact's own force direction, the basis vectors), pushed to the
   boundary along their ray and polished by a local ascent: Newton's method on the KKT system of
   the constraints active there, with the active set adjusted until the multipliers are positive
   and every other constraint holds.
4. **Branch and bound** on the Shor dual (relaxation.py). Where the root's multipliers leave
   M - I singular along some direction v, a slab l <= v . z <= u implies the valid quadratic
   constraint (v . z - l)(v . z - u) <= 0, whose multiplier adds curvature exactly along v. Nodes
   are cut into slabs along their least-curved direction, best bound first: a narrow middle
   piece around the best point and two outer ones where it lies inside the slab, else in two.
   Each node's dual runs the barrier path of kernel.py (log det term, dual polish, corner snap)
   from mu = 2 at barrier weight NODE_TAU_START; every iterate with M - I positive definite
   gives a valid bound, so a node stops as soon as its bound falls below the best point
   (pruned), or, in the first nodes of a tree, as soon as it provably cannot be (then it is cut
   at once). The largest of the open nodes' bounds, the pruned ones' and the best point's value
   is the proven bound.

Constraints are kept as g_k(z) = z^T G_k z - c_k . z + e_k <= 0 with G_k by its signed rank
factors F_k (A_k^T for a contact, v for a slab, two columns of opposite sign for a cut), so the
barrier Hessian costs O(rank^2 m) per pair instead of full matrix products. Every bound is a value
of the dual function at valid multipliers (>= 0, or inside their cone) where M - I is positive
definite (checked by a Cholesky factorisation), so it is valid whatever the cuts and whatever
path found the multipliers.
Everything is in normalised null-space coordinates (problem.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernel import _cho_solve, _cholesky, _cone_slack, _matmul, _solve_sample, _solve_square, _symmetric_eigen
from .relaxation import FLOOR, POLISH_BELOW, TAU_FACTOR

#: a node's bound is needed to well within the certificate's gap (1e-6), not to the root's 1e-10
NODE_PATH_GAP = 1e-7
#: Newton steps per node at most
NODE_STEPS = 60
#: a node's barrier weight starts here (the root's path starts at 0.1). Measured on the bundled
#: dyad and a simulated 4,000-sample one: 0.1 -> 41 nodes per open sample, 0.02 -> 15 (both 100%
#: certified); 0.003 and below stall (95% and 59% certified within the budget)
NODE_TAU_START = 0.02
#: a node is closed once its bound is within this share of the certificate's gap above the best
#: point: the largest closed bound then still certifies
PRUNE_SHARE = 0.5
#: two slab directions closer than this (|cos|) are the same one
SAME_DIRECTION = 0.95
#: a slab narrower than this fraction of the search radius is not cut again along its direction
THIN = 1e-3
#: the middle piece of a slab cut around the best point spans this share of the slab's width (a
#: new slab's: 2 radius). Measured on the 100 Hz dyad of 10 kg and a 500 Hz one, cutting new slabs
#: so too, not only existing ones: 22,466 and 16,320 nodes instead of 28,415 and 23,171; with a
#: new slab's middle piece at 1/128 or 1/32: 23,597 and 17,141, 22,873 and 18,718
TRISECT = 1.0 / 64.0
#: tangent cuts per open sample at most (tangent_cuts), and their multipliers' start on a cold path
CUTS, CUT_START = 24, 0.03
#: the certificate's path (_certificate): the barrier weight it starts at, cold and warm from the
#: previous sample, and the factor it falls by at each return to the path. The root's factor
#: (0.01) is too fast here: the path with cuts then leaves the central path and stalls near
#: tau = 1e-7, 1e-2 above the bound the cuts give (checked with an SDP solver). Measured on a
#: simulated 20,000-sample dyad against the root's factor, cuts from 0.3 and a warm start at 1e-4:
#: 12.2% of its samples need a tree instead of 13.5%, 8% fewer nodes.
CERT_TAU_COLD, CERT_TAU_WARM, CERT_TAU_FACTOR = 0.1, 1e-3, 0.1
#: Newton steps of that path at most: it certifies within these or (measured) hardly ever later
CERT_STEPS = 15
#: the certificate with SOC-RLT cones (_cone_certificate), where the cuts do not prove a sample:
#: pairs (touched ball, other ball) at most, the cones' multiplier lam at the start of a cold
#: path, the barrier weight cold and warm, its factor and the steps at most. Measured on a
#: simulated 20 s dyad: cold paths from 0.3 or with a factor of 0.2 gave the same trees; 25 steps
#: instead of 40 left 6.5% of the samples to a tree instead of 6.2%, 60 steps the same as 40. A
#: warm path (from the previous sample's cones, _carried_bound) at 1e-4 instead of 1e-2 or 1e-3:
#: 165 us instead of 240 us (and 167 us) per such sample, the same trees
CONES, CONE_START = 12, 0.3
CONE_TAU_COLD, CONE_TAU_WARM, CONE_TAU_FACTOR, CONE_STEPS = 1.0, 1e-4, 0.3, 40
#: after the cones fail on a sample (two local maxima compete, typically for a run of samples),
#: the next CONE_RETRY with the same balls touched try only the directed cuts (directed_cuts),
#: not the full cone path. Measured on a dyad before the directed cuts (method alone, one run):
#: 0 -> 3.93 s (5.2% of the samples to a tree), 3 -> 3.63 s (5.7%), 8 -> 3.71 s (6.2%), 30 ->
#: 3.83 s (7.3%). On the 100 Hz dyad of 10 kg, trying the directed cuts there cut the samples
#: that need a tree from 5.1% to 4.1%
CONE_RETRY = 3
#: a node back on its path at barrier weight <= SPLIT_TAU whose bound, less twice the barrier's
#: gap, is still above the best point cannot be pruned: it is cut at once, in the first
#: EARLY_NODES nodes of a sample. Measured on a simulated dyad: 11% fewer nodes, each of fewer
#: steps; without the node limit a random 6-contact planar sample ran out of its budget (the
#: early multipliers pick poorer cuts there), with it that sample takes 157 nodes instead of 57.
#: A tree that runs out of half the budget so (2 samples in 20,000 of a dyad) is grown again
#: without them with the other half
SPLIT_TAU, EARLY_NODES = 2e-4, 64
#: a warm start raises every multiplier to this share of the largest
WARM_FLOOR = 1e-3
#: a ball counts as touched by a point within this share of its radius
ACTIVE = 1e-7
#: a ball the previous sample's optimum touched is off by this (relative to |z|^2) on the next
#: sample at most, at 1 kHz under sensor noise (measured: ~1e-2)
FOLLOW_ACTIVE = 5e-2
#: local maxima carried from one sample to the next
POOL = 4
#: rounds of a local ascent (_ascend) at most
ASCENT_ROUNDS = 40


@njit(cache=True, error_model="numpy")
def _closes(bound, value, gap):
    """Whether a bound proves value within the relative gap (an infinite bound never does)."""
    return np.isfinite(bound) and bound - value <= gap * max(bound, 1e-12)


@njit(cache=True, error_model="numpy")
def live_contacts_of(blocks):
    """Contacts whose block A_i is not zero (a zero-force contact's is): those that constrain z."""
    n, d, m = blocks.shape
    live = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        s = 0.0
        for a in range(d):
            for p in range(m):
                s += blocks[i, a, p] ** 2
        live[i] = s > 1e-14
    return live


@njit(cache=True, error_model="numpy")
def _ray(blocks, forces, z, out):
    """The boundary point along the ray through z (problem.ray_to_boundary for one point);
    returns its squared length."""
    n, d, m = blocks.shape
    length = 0.0
    for p in range(m):
        length += z[p] * z[p]
    length = np.sqrt(length)
    t = np.inf
    if length > 0.0:
        for i in range(n):
            quad = 0.0
            lin = 0.0
            for a in range(d):
                x = 0.0
                for p in range(m):
                    x += blocks[i, a, p] * z[p]
                x /= length
                quad += x * x
                lin += forces[i, a] * x
            if quad > 1e-24:
                t = min(t, lin / quad)
    if not (np.isfinite(t) and t > 0.0):
        t = 0.0
    value = 0.0
    for p in range(m):
        out[p] = t * z[p] / length if length > 0.0 else 0.0
        value += out[p] * out[p]
    return value


@njit(cache=True, error_model="numpy")
def _contact_terms(blocks, forces, z, g, v):
    """g_i(z) = |A_i z|^2 - f_i . A_i z and its gradient v_i = A_i^T (2 A_i z - f_i)."""
    n, d, m = blocks.shape
    for i in range(n):
        gi = 0.0
        for p in range(m):
            v[i, p] = 0.0
        for a in range(d):
            x = 0.0
            for p in range(m):
                x += blocks[i, a, p] * z[p]
            gi += x * x - forces[i, a] * x
            for p in range(m):
                v[i, p] += blocks[i, a, p] * (2.0 * x - forces[i, a])
        g[i] = gi


@njit(cache=True, error_model="numpy")
def _kkt_newton(blocks, forces, z, active, mu, steps):
    """Newton on 2 z = sum_A mu_i v_i(z), g_i(z) = 0 (i in A); z and mu updated in place.
    Returns the residual norm reached (inf if the system was singular)."""
    n, d, m = blocks.shape
    g = np.empty(n)
    v = np.empty((n, m))
    index = np.empty(n, dtype=np.int64)
    a = 0
    for i in range(n):
        if active[i]:
            index[a] = i
            a += 1
    size = m + a
    jac = np.empty((size, size))
    rhs = np.empty(size)
    residual = np.inf
    for _ in range(steps):
        _contact_terms(blocks, forces, z, g, v)
        residual = 0.0
        for p in range(m):
            r = 2.0 * z[p]
            for k in range(a):
                r -= mu[index[k]] * v[index[k], p]
            rhs[p] = -r
            residual += r * r
        for k in range(a):
            rhs[m + k] = -g[index[k]]
            residual += g[index[k]] ** 2
        residual = np.sqrt(residual)
        if residual <= 1e-14:
            break
        # d/dz (2 z - sum mu_i v_i) = 2 I - 2 sum mu_i A_i^T A_i
        for p in range(m):
            for q in range(m):
                s = 2.0 if p == q else 0.0
                for k in range(a):
                    i = index[k]
                    for c in range(d):
                        s -= 2.0 * mu[i] * blocks[i, c, p] * blocks[i, c, q]
                jac[p, q] = s
            for k in range(a):
                jac[p, m + k] = -v[index[k], p]
                jac[m + k, p] = v[index[k], p]
        for k in range(a):
            for j in range(a):
                jac[m + k, m + j] = 0.0
        if not _solve_square(jac, rhs):
            return np.inf
        for p in range(m):
            z[p] += rhs[p]
        for k in range(a):
            mu[index[k]] += rhs[m + k]
    return residual


@njit(cache=True, error_model="numpy")
def _multipliers(v, point, active, mu):
    """Least-squares multipliers of 2 z = sum_A mu_i v_i over the active set; False if singular."""
    n, m = v.shape
    count = 0
    index = np.empty(n, dtype=np.int64)
    for i in range(n):
        if active[i]:
            index[count] = i
            count += 1
    normal = np.empty((count, count))
    rhs = np.empty(count)
    for r in range(count):
        rhs[r] = 0.0
        for p in range(m):
            rhs[r] += 2.0 * v[index[r], p] * point[p]
        for c in range(count):
            s = 0.0
            for p in range(m):
                s += v[index[r], p] * v[index[c], p]
            normal[r, c] = s
    if not _solve_square(normal, rhs):
        return False
    for r in range(count):
        mu[index[r]] = rhs[r]
    return True


@njit(cache=True, error_model="numpy")
def _tangent_step(blocks, forces, point, value, active, g, v, trial, out):
    """One projected-gradient step along the boundary: the gradient 2 z projected onto the
    tangent space of the near-active constraints, then back to the boundary along the ray,
    halving until |z|^2 grows. Returns the new value (the old one if no step gained)."""
    n, d, m = blocks.shape
    mu = np.zeros(n)
    direction = np.empty(m)
    for p in range(m):
        direction[p] = 2.0 * point[p]
    if _multipliers(v, point, active, mu):
        for i in range(n):
            if active[i]:
                for p in range(m):
                    direction[p] -= mu[i] * v[i, p]
    size = 0.0
    for p in range(m):
        size += direction[p] ** 2
    if not size > 1e-30 * max(value, 1e-300):
        return value
    alpha = np.sqrt(value / size)
    for _ in range(20):
        for p in range(m):
            trial[p] = point[p] + alpha * direction[p]
        reached = _ray(blocks, forces, trial, out)
        if reached > value * (1.0 + 1e-15):
            return reached
        alpha *= 0.5
    return value


@njit(cache=True, error_model="numpy")
def _concave_along(blocks, forces, z, active, mu):
    """Second-order condition at a KKT point z: the Lagrangian's Hessian 2 (I - sum mu_i G_i) is
    negative semidefinite on the tangent space of the active constraints."""
    n, d, m = blocks.shape
    g = np.empty(n)
    v = np.empty((n, m))
    _contact_terms(blocks, forces, z, g, v)
    # projector onto the tangent space: I - V^T (V V^T)^{-1} V over the active rows
    projector = np.eye(m)
    for i in range(n):
        if not active[i]:
            continue
        # Gram-Schmidt: remove the already projected-out directions from v_i, then project it out
        row = np.zeros(m)
        for p in range(m):
            for q in range(m):
                row[p] += projector[p, q] * v[i, q]
        size = 0.0
        for p in range(m):
            size += row[p] ** 2
        if size > 1e-24:
            for p in range(m):
                for q in range(m):
                    projector[p, q] -= row[p] * row[q] / size
    hessian = np.eye(m)
    for i in range(n):
        if active[i]:
            for a in range(d):
                for p in range(m):
                    for q in range(m):
                        hessian[p, q] -= mu[i] * blocks[i, a, p] * blocks[i, a, q]
    half = np.empty((m, m))
    _matmul(hessian, projector, half)
    reduced = np.empty((m, m))
    _matmul(projector, half, reduced)
    return _symmetric_eigen(reduced, half)[m - 1] <= 1e-9   # half: scratch for the eigenvectors


@njit(cache=True, error_model="numpy")
def _local_maximum(blocks, forces, trial, active, mu, moved, at_least, strict):
    """Whether trial, a point where Newton on the KKT system of its active set converged with
    multipliers mu, is a local maximum: feasible as it stands (its ray to the boundary, into
    moved, does not shorten it), multipliers non-negative (positive where strict), and no ascent
    direction along the active surfaces. Returns (|moved|^2, whether); not checked (False) where
    |moved|^2 is below at_least."""
    n, m = active.shape[0], trial.shape[0]
    reached = _ray(blocks, forces, trial, moved)
    if reached < at_least:
        return reached, False
    length = 0.0
    for p in range(m):
        length += trial[p] ** 2
    positive = reached >= length * (1.0 - 1e-9)
    for i in range(n):
        if active[i] and (not mu[i] > 0.0 if strict else mu[i] < 0.0):
            positive = False
    if positive:
        positive = _concave_along(blocks, forces, moved, active, mu)
    return reached, positive


@njit(cache=True, error_model="numpy")
def _ascend(blocks, forces, live, z, steps=ASCENT_ROUNDS):
    """Polish a feasible point to a nearby local maximum (a KKT point); z is replaced by the best
    feasible point seen, never a worse one. Returns its squared length and whether it is a KKT
    point (Newton converged on its active set, multipliers non-negative, every constraint met).

    Each round takes the constraints active to a tolerance and tries Newton on their KKT system
    (quadratic convergence once that set is right); where Newton does not land on a better
    feasible point, a projected-gradient step along the boundary moves on instead.
    """
    n, d, m = blocks.shape
    best = np.empty(m)
    value = _ray(blocks, forces, z, best)
    if value == 0.0:
        for p in range(m):
            z[p] = 0.0
        return 0.0, False
    kkt = False
    point = best.copy()
    trial = np.empty(m)
    moved = np.empty(m)
    g = np.empty(n)
    v = np.empty((n, m))
    active = np.zeros(n, dtype=np.bool_)
    mu = np.zeros(n)
    for _ in range(steps):
        _contact_terms(blocks, forces, point, g, v)
        count = 0
        for i in range(n):
            active[i] = live[i] and g[i] >= -1e-3 * value
            count += active[i]
        if count <= m and _multipliers(v, point, active, mu):
            for p in range(m):
                trial[p] = point[p]
            if _kkt_newton(blocks, forces, trial, active, mu, 12) <= 1e-10:
                reached, positive = _local_maximum(blocks, forces, trial, active, mu, moved, value * (1.0 - 1e-14),
                                                   False)
                if reached >= value * (1.0 - 1e-14):
                    if reached > value:
                        value = reached
                        for p in range(m):
                            best[p] = moved[p]
                            point[p] = moved[p]
                    if positive:
                        kkt = True     # feasible, multipliers non-negative: a KKT point
                        break
        # the active set by tolerance was wrong: move along the boundary and try again
        for i in range(n):
            active[i] = live[i] and g[i] >= -1e-9 * value
        reached = _tangent_step(blocks, forces, point, value, active, g, v, trial, moved)
        if not reached > value:
            break
        value = reached
        for p in range(m):
            best[p] = moved[p]
            point[p] = moved[p]
    for p in range(m):
        z[p] = best[p]
    return value, kkt


@njit(cache=True, error_model="numpy")
def _follow(blocks, forces, live, z, polish=ASCENT_ROUNDS):
    """Follow a local maximum of the previous sample to this one: Newton on the KKT system of the
    balls it touched, from where it was (its active set rarely changes from one sample to the
    next, while the tolerance-based guess of _ascend from its boundary point often misses one
    under sensor noise); the polish of _ascend (at most polish rounds) where that does not land on
    a verified KKT point. z is replaced by the point reached. Returns (its squared length, whether
    it is a KKT point)."""
    n, d, m = blocks.shape
    g = np.empty(n)
    v = np.empty((n, m))
    _contact_terms(blocks, forces, z, g, v)
    value = 0.0
    for p in range(m):
        value += z[p] ** 2
    active = np.zeros(n, dtype=np.bool_)
    count = 0
    scale = 0.0
    for i in range(n):
        scale = max(scale, abs(g[i]))
    for i in range(n):
        # active before: on the previous sample's boundary g_i was 0; here it is off by the change
        active[i] = live[i] and abs(g[i]) <= FOLLOW_ACTIVE * max(value, 1e-300)
        count += active[i]
    mu = np.zeros(n)
    trial = z.copy()
    moved = np.empty(m)
    # a ball near its boundary that the optimum has left shows as a multiplier <= 0, or makes Newton
    # fail: it is dropped and Newton runs again, far cheaper than the polish (measured on 3,000
    # samples of a dyad: 358 follows went on to the polish, 3 after the drops; 15.6 -> 10.8 us)
    while 0 < count <= m and _multipliers(v, trial, active, mu):
        worst = -1
        if _kkt_newton(blocks, forces, trial, active, mu, 12) <= 1e-10:
            reached, positive = _local_maximum(blocks, forces, trial, active, mu, moved, -np.inf, True)
            if positive:
                for p in range(m):
                    z[p] = moved[p]
                return reached, True
            for i in range(n):
                if active[i] and not mu[i] > 0.0 and (worst < 0 or mu[i] < mu[worst]):
                    worst = i
        else:
            for i in range(n):
                if active[i] and (worst < 0 or abs(g[i]) > abs(g[worst])):
                    worst = i
        if worst < 0:
            break
        active[worst] = False
        count -= 1
        for p in range(m):
            trial[p] = z[p]
    _ray(blocks, forces, z, trial)
    for p in range(m):
        z[p] = trial[p]
    return _ascend(blocks, forces, live, z, polish)


@njit(cache=True, error_model="numpy")
def _factor_matrix(factor, sign, rank, count, mu, m, shifted, low):
    """M - I = sum_k mu_k G_k - I (G_k from its signed rank factors) and its Cholesky factor; False
    if not positive definite."""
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
    return _cholesky(shifted, low)


@njit(cache=True, error_model="numpy")
def _node_bound(factor, sign, rank, lin, const, live, count, m, mu, prune_below, y, blocks, forces, candidate,
                warm=False, tau_warm=NODE_TAU_START, tau_cold=NODE_TAU_START, steps=NODE_STEPS, split_above=np.inf,
                tau_factor=TAU_FACTOR, cones=None, split_tau=SPLIT_TAU):
    """Shor bound of a node by the Newton path of kernel.py (log det barrier, dual polish, corner
    snap), stopped early once the bound is below prune_below; mu and y are filled in place,
    candidate gets the boundary point of y. Returns (bound, candidate's squared length).

    The path starts at mu = 2 (M - I = I + 2 sum of the slabs' v v^T, as the contacts' G_i sum to
    the identity), the cuts' multipliers at CUT_START (their G_k are indefinite), lowered until
    M - I is positive definite, at barrier weight tau_cold. warm: start from the given mu instead,
    at tau_warm, where M - I is positive definite there. The weight falls by tau_factor at each
    return to the path. cones: the second-order cones of the multipliers (kernel._solve_sample),
    None for none; the path is then not polished, and cold it starts with every cone at
    (CONE_START, 0, ..., 0). split_above, split_tau: the path stops once back on it at a weight
    <= split_tau with its bound, less twice the barrier's gap, above split_above (it cannot
    get below that)."""
    shape = np.full(count, -1, dtype=np.int64) if cones is None else cones[:count]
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
                mu[k] = max(mu[k], np.sqrt(max(mu[k] ** 2 - _cone_slack(mu, shape, k), 0.0)) * (1.0 + WARM_FLOOR)
                            + WARM_FLOOR * top)
        warm = top > 0.0 and _factor_matrix(factor, sign, rank, count, mu, m, shifted, low)
    tau_start = tau_warm
    if warm:
        for k in range(count):
            mus[k] = mu[k]
    else:
        tau_start = tau_cold
        for _ in range(8):
            if _factor_matrix(factor, sign, rank, count, mus, m, shifted, low):
                break
            for k in range(count):
                if rank[k] == 2 and sign[k, 1] < 0.0:
                    mus[k] *= 0.1
    work_mm = np.empty((2, m, m))
    work_m = np.empty((3, m))
    work_nm = np.empty((2, count, m))
    work_nn = np.empty((2, count, count))
    work_n = np.empty((3, count))
    phi, _ = _solve_sample(gram, factor[:count], sign[:count], rank[:count], lin[:count], const[:count], live[:count],
                           steps, NODE_PATH_GAP, FLOOR, tau_factor, tau_start, POLISH_BELOW if cones is None else 0.0,
                           True, mus, y, work_mm, work_m, work_nm, work_nn, work_n, shape, prune_below, True,
                           split_above, split_tau)
    for k in range(count):
        mu[k] = mus[k]
    return phi, _ray(blocks, forces, y, candidate)


@njit(cache=True, error_model="numpy")
def _split_direction(factor, sign, rank, count, mu, m, slab_dir, slab_lo, slab_hi, nslab, radius, out):
    """The least-curved direction of M - I that is not cut thin already in this node."""
    shifted = np.empty((m, m))
    low = np.empty((m, m))
    _factor_matrix(factor, sign, rank, count, mu, m, shifted, low)   # shifted = M - I even where not definite
    if not np.all(np.isfinite(shifted)):
        for p in range(m):
            out[p] = 1.0 if p == 0 else 0.0
        return
    vectors = np.empty((m, m))
    _symmetric_eigen(shifted, vectors)
    for k in range(m):
        usable = True
        for j in range(nslab):
            if slab_hi[j] - slab_lo[j] < THIN * radius:
                dot = 0.0
                for p in range(m):
                    dot += vectors[p, k] * slab_dir[j, p]
                if abs(dot) >= SAME_DIRECTION:
                    usable = False
        if usable:
            for p in range(m):
                out[p] = vectors[p, k]
            return
    for p in range(m):
        out[p] = vectors[p, 0]


@njit(cache=True, error_model="numpy")
def _heap_push(keys, items, size, key, item):
    """Max-heap of (key, item) in arrays; returns the new size."""
    i = size
    keys[i] = key
    items[i] = item
    while i > 0:
        parent = (i - 1) // 2
        if keys[parent] >= keys[i]:
            break
        keys[parent], keys[i] = keys[i], keys[parent]
        items[parent], items[i] = items[i], items[parent]
        i = parent
    return size + 1


@njit(cache=True, error_model="numpy")
def _heap_pop(keys, items, size):
    """Remove the top of the heap; returns (key, item, new size)."""
    key, item = keys[0], items[0]
    size -= 1
    keys[0], items[0] = keys[size], items[size]
    i = 0
    while True:
        left, right, top = 2 * i + 1, 2 * i + 2, i
        if left < size and keys[left] > keys[top]:
            top = left
        if right < size and keys[right] > keys[top]:
            top = right
        if top == i:
            break
        keys[top], keys[i] = keys[i], keys[top]
        items[top], items[i] = items[i], items[top]
        i = top
    return key, item, size


@njit(cache=True, error_model="numpy")
def _constraint_store(count, m, d):
    """Room for count constraints (_load_node): signed rank factors (count, m, max(d, 2)) and
    their signs, ranks, linear terms, constant terms and live flags."""
    width = max(d, 2)
    return (np.zeros((count, m, width)), np.ones((count, width)), np.zeros(count, dtype=np.int64),
            np.zeros((count, m)), np.zeros(count), np.zeros(count, dtype=np.bool_))


@njit(cache=True, error_model="numpy")
def _load_node(blocks, forces, live_contacts, cuts, ncut, slab_dir, slab_lo, slab_hi, nslab, factor, sign, rank, lin,
               const, live):
    """The constraint store of a node: the contacts, the sample's cuts, then the node's slabs;
    returns the count."""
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
def _contact_force(blocks, i, z, out):
    """out = A_i z: contact i's compensating force at z (normalised)."""
    d, m = blocks.shape[1], blocks.shape[2]
    for c in range(d):
        x = 0.0
        for p in range(m):
            x += blocks[i, c, p] * z[p]
        out[c] = x


@njit(cache=True, error_model="numpy")
def _tangent_planes(blocks, forces, live, z, touched, offset, normal):
    """The balls the boundary point z touches (touched) and their tangent half-spaces there,
    t_i(z') = r_i - w_i . (A_i z' - f_i/2) = offset_i + normal_i . z' >= 0 (w_i the ball's outward
    normal at A_i z, r_i = |f_i|/2 its radius)."""
    n, d, m = blocks.shape
    u = np.empty(d)
    for i in range(n):
        touched[i] = False
        if not live[i]:
            continue
        _contact_force(blocks, i, z, u)    # u = A_i z - f_i / 2, from the ball's centre
        radius = 0.0
        size = 0.0
        for c in range(d):
            u[c] -= 0.5 * forces[i, c]
            radius += forces[i, c] ** 2
            size += u[c] ** 2
        radius, size = 0.5 * np.sqrt(radius), np.sqrt(size)
        if not (size > 0.0 and abs(size - radius) <= ACTIVE * radius):
            continue
        touched[i] = True
        offset[i] = radius
        for c in range(d):
            offset[i] += u[c] / size * 0.5 * forces[i, c]
        for p in range(m):
            s = 0.0
            for c in range(d):
                s += blocks[i, c, p] * u[c] / size
            normal[i, p] = -s


@njit(cache=True, error_model="numpy")
def _store_product(a0, a, b0, b, k, cut_factor, cut_lin, cut_const):
    """Cut k: -(a0 + a . z')(b0 + b . z') <= 0, the product of two half-spaces valid on the
    feasible set, as G = -(a b^T + b a^T)/2 by its signed rank factors (a - b)/2 (+) and
    (a + b)/2 (-), linear term a0 b + b0 a and constant -a0 b0."""
    for p in range(a.shape[0]):
        cut_factor[k, p, 0] = 0.5 * (a[p] - b[p])
        cut_factor[k, p, 1] = 0.5 * (a[p] + b[p])
        cut_lin[k, p] = a0 * b[p] + b0 * a[p]
    cut_const[k] = -a0 * b0


@njit(cache=True, error_model="numpy")
def _ball_radius(forces, j):
    """r_j = |f_j|/2: the radius of contact j's ball |A_j z - f_j/2| <= r_j (normalised)."""
    radius = 0.0
    for c in range(forces.shape[1]):
        radius += forces[j, c] ** 2
    return 0.5 * np.sqrt(radius)


@njit(cache=True, error_model="numpy")
def tangent_cuts(blocks, forces, live, z, cut_factor, cut_lin, cut_const, pairs):
    """Valid quadratic constraints that tighten the Shor relaxation near z, a boundary point.

    Every feasible point lies in the half-space of each ball's tangent plane at z,
    t_i(z') = r_i - w_i . (A_i z' - f_i/2) >= 0 (w_i the ball's outward normal at A_i z, r_i its
    radius |f_i|/2), and in the half-space c_j . z' >= 0 of each ball's tangent plane at the
    origin (f_j . f_cj >= |f_cj|^2 >= 0). Products of two such half-spaces are >= 0 on the
    feasible set (RLT, "reformulation-linearisation"): g(z') = -(a0 + a . z')(b0 + b . z') <= 0 with
    t_i = a0 + a . z' (a = -A_i^T w_i) and the other factor c_j . z' (b0 = 0, j != i) or t_k
    (k > i, also touched). Its G = -(a b^T + b a^T)/2 is stored by its signed rank factors
    (a - b)/2 (+) and (a + b)/2 (-), its linear term is a0 b + b0 a and its constant -a0 b0. All
    are 0 at z (t_i(z) = 0). With them the relaxation is tight at z in most samples where the
    plain one is not (measured with an SDP solver on simulated dyads: 88% of those; the products
    with the ball's own c_i add nothing and are left out). pairs gets (i, j) of each cut, j >= N
    for (i, t_{j - N}). Returns the count, at most cut_factor.shape[0]."""
    n, d, m = blocks.shape
    count = 0
    touched = np.zeros(n, dtype=np.bool_)
    normal = np.zeros((n, m))          # a_i = -A_i^T w_i: t_i(z') = offset_i + a_i . z'
    offset = np.zeros(n)
    _tangent_planes(blocks, forces, live, z, touched, offset, normal)
    second = np.empty(m)
    # (i, j): t_i (c_j . z); (i, n + k): t_i t_k, both touched (0 at z with a zero gradient)
    for i in range(n):
        for j in range(n + n):
            if count == cut_factor.shape[0]:
                return count
            k = j - n
            if not touched[i] or j == i or (j < n and not live[j]) or (j >= n and not (k > i and touched[k])):
                continue
            pairs[count, 0], pairs[count, 1] = i, j
            for p in range(m):
                second[p] = normal[k, p] if j >= n else 0.0
                if j < n:
                    for c in range(d):
                        second[p] += blocks[j, c, p] * forces[j, c]
            _store_product(offset[i], normal[i], offset[k] if j >= n else 0.0, second, count, cut_factor, cut_lin,
                           cut_const)
            count += 1
    return count


@njit(cache=True, error_model="numpy")
def _improve(blocks, forces, live, candidate, best, best_value, pool, pool_size):
    """Polish a node's boundary point; if it beats the best point, it becomes the best (copied
    into best) and joins the pool of local maxima. Returns (best value, pool size)."""
    value, _ = _ascend(blocks, forces, live, candidate)
    if value > best_value:
        best_value = value
        for p in range(best.shape[0]):
            best[p] = candidate[p]
        pool_size = _remember(pool, pool_size, candidate, value)
    return best_value, pool_size


@njit(cache=True, error_model="numpy")
def branch_and_bound(blocks, forces, best, best_value, root_bound, nodes, gap, pool, pool_size, early=EARLY_NODES):
    """Tighten one normalised sample's bound and improve its point.

    blocks (N, d, m), forces (N, d), best (m,) a feasible point (updated in place), root_bound a
    proven bound. The root is solved again by the node path: the batched relaxation stops after
    ROOT_STEPS, which certifies where it is tight, but its multipliers where it is not are a poor
    start for the tree (measured on simulated dyads: a 2,000-node budget then ran out). Local
    maxima found go into pool (POOL, m).
    Returns (best value, proven bound <= root_bound, nodes spent, pool size).
    """
    n, d, m = blocks.shape
    slabs = 2 * m
    capacity = nodes + 4
    kmax = n + slabs
    cuts = (np.zeros((0, m, 2)), np.zeros((0, m)), np.zeros(0))   # nodes carry no tangent cuts (they do not pay there)
    node_dir = np.zeros((capacity, slabs, m))
    node_lo = np.zeros((capacity, slabs))
    node_hi = np.zeros((capacity, slabs))
    node_n = np.zeros(capacity, dtype=np.int64)
    node_y = np.zeros((capacity, m))        # where a new slab is cut: at the node maximiser y
    node_split = np.zeros((capacity, m))
    keys = np.empty(capacity)
    items = np.empty(capacity, dtype=np.int64)
    factor, sign, rank, lin, const, live = _constraint_store(kmax, m, d)
    live_contacts = live_contacts_of(blocks)
    candidate = np.empty(m)
    mu = np.zeros(kmax)
    y = np.empty(m)

    count = _load_node(blocks, forces, live_contacts, cuts, 0, node_dir[0], node_lo[0], node_hi[0], 0, factor, sign,
                       rank, lin, const, live)
    bound, value = _node_bound(factor, sign, rank, lin, const, live, count, m, mu, -np.inf, y, blocks, forces,
                               candidate)
    spent = 1
    if not np.isfinite(bound):
        return best_value, root_bound, spent, pool_size
    root_bound = min(root_bound, bound)
    # |z| <= radius on the feasible set, from the smaller of the two bounds: a certificate that
    # gave up (_gives_up) passes a loose one, and wider slabs cost nodes (measured on 300 spread
    # dyad samples: 4,772 nodes instead of 6,002)
    radius = np.sqrt(max(root_bound, 0.0)) * (1.0 + 1e-9)
    if value > best_value:
        best_value, pool_size = _improve(blocks, forces, live_contacts, candidate, best, best_value, pool, pool_size)
    for p in range(m):
        node_y[0, p] = y[p]
    _split_direction(factor, sign, rank, count, mu, m, node_dir[0], node_lo[0], node_hi[0], 0, radius, node_split[0])
    size = _heap_push(keys, items, 0, root_bound, 0)
    used = 1
    pruned = -np.inf
    ends = np.empty(2)
    axis = np.empty(m)          # the unit direction of the slab being cut
    while size > 0 and spent < nodes and used + 3 <= capacity:
        top = keys[0]
        if _closes(top, best_value, gap):
            break
        top, parent, size = _heap_pop(keys, items, size)
        if top <= best_value * (1.0 + PRUNE_SHARE * gap):
            pruned = max(pruned, top)
            continue
        direction = node_split[parent]
        at = 0.0
        for p in range(m):
            at += direction[p] * node_y[parent, p]
        # an existing slab along the direction is halved; else a new slab is cut at the maximiser
        existing = -1
        for j in range(node_n[parent]):
            dot = 0.0
            for p in range(m):
                dot += node_dir[parent, j, p] * direction[p]
            if abs(dot) > SAME_DIRECTION:
                existing = j
        if existing < 0 and node_n[parent] == slabs:
            existing = 0
            for j in range(1, slabs):
                if node_hi[parent, j] - node_lo[parent, j] > node_hi[parent, existing] - node_lo[parent, existing]:
                    existing = j
        # where to cut: around the best point where it lies inside the slab (a narrow middle piece
        # that closes at once and two outer pieces without it), the slab an existing one or new;
        # else an existing slab in halves, a new one at the maximiser
        if existing >= 0:
            lower, upper = node_lo[parent, existing], node_hi[parent, existing]
            for p in range(m):
                axis[p] = node_dir[parent, existing, p]
            ends[0] = 0.5 * (lower + upper)
        else:
            lower, upper = -radius, radius
            norm = 0.0
            for p in range(m):
                norm += direction[p] ** 2
            length = np.sqrt(norm)
            for p in range(m):
                axis[p] = direction[p] / length
            ends[0] = min(max(at, -0.9 * radius), 0.9 * radius)
        inside = 0.0
        for p in range(m):
            inside += axis[p] * best[p]
        margin = TRISECT * (upper - lower)
        pieces = 2
        if best_value > 0.0 and lower + 2.0 * margin < inside < upper - 2.0 * margin:
            ends[0], ends[1], pieces = inside - margin, inside + margin, 3
        for side in range(pieces):
            child = used
            used += 1
            k_slabs = node_n[parent]
            for j in range(k_slabs):
                node_lo[child, j] = node_lo[parent, j]
                node_hi[child, j] = node_hi[parent, j]
                for p in range(m):
                    node_dir[child, j, p] = node_dir[parent, j, p]
            low_end = lower if side == 0 else ends[side - 1]
            high_end = upper if side == pieces - 1 else ends[side]
            if existing >= 0:
                node_lo[child, existing] = low_end
                node_hi[child, existing] = high_end
            else:
                for p in range(m):
                    node_dir[child, k_slabs, p] = axis[p]
                node_lo[child, k_slabs] = low_end
                node_hi[child, k_slabs] = high_end
                k_slabs += 1
            node_n[child] = k_slabs
            count = _load_node(blocks, forces, live_contacts, cuts, 0, node_dir[child], node_lo[child],
                               node_hi[child], k_slabs, factor, sign, rank, lin, const, live)
            prune_below = best_value * (1.0 + PRUNE_SHARE * gap)
            bound, value = _node_bound(factor, sign, rank, lin, const, live, count, m, mu, prune_below, y, blocks, forces,
                                       candidate, split_above=prune_below if spent < early else np.inf)
            spent += 1
            for p in range(m):
                node_y[child, p] = y[p]
            if value > best_value * (1.0 + 1e-12):
                best_value, pool_size = _improve(blocks, forces, live_contacts, candidate, best, best_value, pool,
                                                 pool_size)
            if not bound <= top:   # a child lies inside its parent (and NaN counts as no better)
                bound = top
            if bound > prune_below:
                _split_direction(factor, sign, rank, count, mu, m, node_dir[child], node_lo[child], node_hi[child],
                                 k_slabs, radius, node_split[child])
                size = _heap_push(keys, items, size, bound, child)
            else:
                pruned = max(pruned, bound)
    proven = max(pruned, best_value)
    for k in range(size):
        proven = max(proven, keys[k])
    return best_value, min(proven, root_bound), spent, pool_size


@njit(cache=True, error_model="numpy")
def _remember(pool, size, z, value):
    """Keep the best distinct local maxima in pool (capacity rows), best first; returns the size."""
    m = z.shape[0]
    for k in range(size):
        dist = 0.0
        for p in range(m):
            dist += (pool[k, p] - z[p]) ** 2
        if dist <= 1e-12 * max(value, 1e-300):
            return size
    slot = size
    if size == pool.shape[0]:
        last = 0.0
        for p in range(m):
            last += pool[size - 1, p] ** 2
        if last >= value:
            return size
        slot = size - 1
    else:
        size += 1
    while slot > 0:
        above = 0.0
        for p in range(m):
            above += pool[slot - 1, p] ** 2
        if above >= value:
            break
        for p in range(m):
            pool[slot, p] = pool[slot - 1, p]
        slot -= 1
    for p in range(m):
        pool[slot, p] = z[p]
    return size


@njit(cache=True, error_model="numpy")
def _start_points(blocks, forces, count):
    """Cold-start directions: each contact's own force direction, then +-basis vectors."""
    n, d, m = blocks.shape
    starts = np.zeros((count, m))
    k = 0
    for i in range(n):
        if k == count:
            break
        for p in range(m):
            s = 0.0
            for a in range(d):
                s += blocks[i, a, p] * forces[i, a]
            starts[k, p] = s
        k += 1
    for p in range(m):
        for sign in (1.0, -1.0):
            if k < count:
                starts[k, p] = sign
                k += 1
    return starts[:k]


@njit(cache=True, error_model="numpy")
def _bound_at(factor, sign, rank, lin, const, count, mu, m):
    """phi(mu) of the constraints without a Newton step; inf where M - I is not positive
    definite, and then the smallest eigenvalue of M - I as second value."""
    shifted = np.empty((m, m))
    low = np.empty((m, m))
    if not _factor_matrix(factor, sign, rank, count, mu, m, shifted, low):
        _factor_matrix(factor, sign, rank, count, mu, m, shifted, low)   # shifted = M - I again
        if not np.all(np.isfinite(shifted)):
            return np.inf, 0.0   # overflowed multipliers: not definite, and no shift to suggest
        return np.inf, _symmetric_eigen(shifted, low)[0]
    b = np.zeros(m)
    for k in range(count):
        for p in range(m):
            b[p] += mu[k] * lin[k, p]
    y = np.empty(m)
    _cho_solve(low, b, y)
    phi = 0.0
    for p in range(m):
        phi += b[p] * y[p]
    shift = 0.0
    for k in range(count):
        shift += mu[k] * const[k]
    return 0.25 * phi - shift, 0.0


@njit(cache=True, error_model="numpy")
def _carried_bound(factor, sign, rank, lin, const, count, live, mu, m):
    """phi at a certificate carried from the previous sample (fitted by _rescale); where M - I is
    not positive definite there (mostly so), the contacts' multipliers, whose G_i sum to I, are
    first raised past its smallest eigenvalue, so that mu is a warm start for the path either way.
    Returns phi (inf where M - I was not positive definite)."""
    phi, lowest = _bound_at(factor, sign, rank, lin, const, count, mu, m)
    if not np.isfinite(phi):
        for i in range(live.shape[0]):
            if live[i]:
                mu[i] += 1e-3 - 1.5 * lowest
    return phi


@njit(cache=True, error_model="numpy")
def _gives_up(value, gap, give_up):
    """The value a certificate's path for a point of squared length value stops above
    (split_above of kernel._solve_sample), at any return to the central path: there
    phi - nu tau <= phi* (nu the barrier's parameter), so where phi less twice that is still
    above the largest bound that proves the point within the relative gap (_closes), no
    multipliers of these constraints prove it; inf (never) where give_up is False. Measured on
    simulated dyads (alternating with the path run to its end, in one process): the
    certification took 7-10% less on four of them, 0-4% less on three others, though the failed
    paths' multipliers carried to the next sample are poorer starts (6-11% more nodes)."""
    return value / (1.0 - gap) if give_up else np.inf


@njit(cache=True, error_model="numpy")
def _certificate(blocks, forces, live, z, value, cuts, ncut, pairs, mu, reuse, gap, give_up=True):
    """A bound on |z'|^2 that proves the local maximum z (value = |z|^2) globally optimal where the
    Shor relaxation with the tangent cuts at z (tangent_cuts) is tight: its dual over the contacts
    and the cuts. reuse: mu (N + ncut) holds the previous sample's certificate for the same cuts;
    fitted to z (_rescale), it often still holds (one Cholesky factorisation); else the Newton
    path runs, warm from it where possible (_carried_bound), cold otherwise. give_up: the path
    stops once it proves that its cuts cannot certify z (_gives_up). mu gets the multipliers of
    the bound returned (inf where the path broke down)."""
    n, d, m = blocks.shape
    count = n + ncut
    factor, sign, rank, lin, const, flags = _constraint_store(count, m, d)
    _load_node(blocks, forces, live, cuts, ncut, np.zeros((0, m)), np.zeros(0), np.zeros(0), 0, factor, sign, rank,
               lin, const, flags)
    target = value * (1.0 + PRUNE_SHARE * gap)
    owner = np.full(count, -1, dtype=np.int64)
    for c in range(ncut):
        owner[n + c] = pairs[c, 0]
    warm = reuse and _rescale(blocks, forces, z, factor, sign, rank, lin, count, owner, mu)
    if warm:
        phi = _carried_bound(factor, sign, rank, lin, const, count, live, mu, m)
        if phi <= target:
            return phi
    y = np.empty(m)
    candidate = np.empty(m)
    bound, _ = _node_bound(factor, sign, rank, lin, const, flags, count, m, mu, target, y, blocks, forces, candidate,
                           warm, CERT_TAU_WARM, CERT_TAU_COLD, CERT_STEPS, _gives_up(value, gap, give_up),
                           CERT_TAU_FACTOR, None, np.inf)
    return bound


@njit(cache=True, error_model="numpy")
def cone_constraints(blocks, forces, live, z, factor, sign, rank, lin, const, flags, cones, owner):
    """The Shor dual's constraints with the SOC-RLT products at the boundary point z: the contacts,
    then for each touched ball i and each other live ball j (CONES pairs at most) one
    second-order cone of d + 1 constraints. Returns the count (cones and owner filled: owner[k]
    = i for a cone of ball i, -1 for a contact).

    t_i(z') >= 0 (i's tangent half-space at z, tangent_cuts) and |u_j(z')| <= r_j (ball j, with
    u_j = A_j z' - f_j/2) give t_i(z') (lam r_j - w . u_j(z')) >= 0 for every lam >= |w|: the
    products of t_i with all of ball j's tangent half-spaces at once. As constraints g <= 0 with
    multipliers (lam, w) in the cone: h_0 = -r_j t_i (linear) and h_c = t_i u_jc (c = 1..d, G of
    rank 2 with signed factors (a + A_jc)/2 (+) and (a - A_jc)/2 (-), a = normal_i, A_jc the c-th
    row of A_j). Measured with an SDP solver on simulated dyads, they close every open sample the
    tangent cuts leave open with four balls touched, except where two local maxima compete."""
    n, d, m = blocks.shape
    none = np.zeros((0, m))
    count = _load_node(blocks, forces, live, (np.zeros((0, m, 2)), none, np.zeros(0)), 0, none, np.zeros(0),
                       np.zeros(0), 0, factor, sign, rank, lin, const, flags)
    for k in range(count):
        cones[k], owner[k] = -1, -1
    touched = np.zeros(n, dtype=np.bool_)
    offset = np.zeros(n)
    normal = np.zeros((n, m))
    _tangent_planes(blocks, forces, live, z, touched, offset, normal)
    pairs = 0
    for i in range(n):
        for j in range(n):
            if not touched[i] or j == i or not live[j] or pairs == CONES:
                continue
            pairs += 1
            radius = _ball_radius(forces, j)
            head = count
            for c in range(d + 1):
                k = count
                count += 1
                cones[k], owner[k], flags[k] = head, i, True
                sign[k, 0], sign[k, 1] = 1.0, -1.0
                if c == 0:
                    rank[k] = 0
                    const[k] = -radius * offset[i]
                    for p in range(m):
                        lin[k, p] = radius * normal[i, p]
                        factor[k, p, 0], factor[k, p, 1] = 0.0, 0.0
                    continue
                rank[k] = 2
                gamma = -0.5 * forces[j, c - 1]
                const[k] = offset[i] * gamma
                for p in range(m):
                    beta = blocks[j, c - 1, p]
                    factor[k, p, 0] = 0.5 * (normal[i, p] + beta)
                    factor[k, p, 1] = 0.5 * (normal[i, p] - beta)
                    lin[k, p] = -(offset[i] * beta + gamma * normal[i, p])
    return count


@njit(cache=True, error_model="numpy")
def _in_cones(mu, cones, count):
    """Whether mu is a valid multiplier: >= 0 where plain, lam >= |w| in every cone."""
    for k in range(count):
        if cones[k] < 0 and not mu[k] >= 0.0:
            return False
        if cones[k] == k and not (mu[k] >= 0.0 and _cone_slack(mu, cones[:count], k) >= 0.0):
            return False
    return True


@njit(cache=True, error_model="numpy")
def _rescale(blocks, forces, z, factor, sign, rank, lin, count, owner, mu):
    """Fit a certificate of an earlier sample (for the same constraints) to the local maximum z.

    Constraint k >= N (a cut or a cone's) is a product with the tangent half-space t_i of its ball
    i = owner[k] at z, so at z (t_i(z) = 0) its gradient is parallel to ball i's own, v_i: mu is
    a dual optimum exactly where, along each touched ball's v_i, the multipliers' gradients sum
    to this sample's KKT multiplier lambda_i times v_i. Each ball's multipliers, those of its cuts
    and cones included, are scaled together to that (a cone scaled stays a cone); the untouched
    balls' are set to 0. False where z has no positive multipliers."""
    n, d, m = blocks.shape
    g = np.empty(n)
    v = np.empty((n, m))
    _contact_terms(blocks, forces, z, g, v)
    active = np.zeros(n, dtype=np.bool_)
    for k in range(n, count):
        active[owner[k]] = True
    lam = np.zeros(n)
    if not _multipliers(v, z, active, lam):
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
def _cone_certificate(blocks, forces, live, z, value, mu, reuse, gap, give_up=True):
    """A bound on |z'|^2 from the Shor dual with the SOC-RLT cones at z (cone_constraints), where
    the tangent cuts did not prove z: mu (N + CONES (d + 1)) holds the previous sample's
    multipliers where reuse (the same balls touched), fitted to z first (_rescale, one
    Cholesky factorisation where it holds); else the barrier path with the cones' own barrier
    -log(lam^2 - |w|^2), warm from them (_carried_bound) where possible; give_up as for
    _certificate. Returns the bound (inf where the path broke down); mu gets its multipliers."""
    n, d, m = blocks.shape
    capacity = n + CONES * (d + 1)
    factor, sign, rank, lin, const, flags = _constraint_store(capacity, m, d)
    cones = np.full(capacity, -1, dtype=np.int64)
    owner = np.full(capacity, -1, dtype=np.int64)
    count = cone_constraints(blocks, forces, live, z, factor, sign, rank, lin, const, flags, cones, owner)
    target = value * (1.0 + PRUNE_SHARE * gap)
    warm = reuse and _rescale(blocks, forces, z, factor, sign, rank, lin, count, owner, mu) and _in_cones(mu, cones,
                                                                                                        count)
    if warm:
        phi = _carried_bound(factor, sign, rank, lin, const, count, live, mu, m)
        if phi <= target:
            return phi
    y = np.empty(m)
    candidate = np.empty(m)
    bound, _ = _node_bound(factor, sign, rank, lin, const, flags, count, m, mu, target, y, blocks, forces, candidate,
                           warm, CONE_TAU_WARM, CONE_TAU_COLD, CONE_STEPS, _gives_up(value, gap, give_up),
                           CONE_TAU_FACTOR, cones, np.inf)
    return bound if _in_cones(mu, cones, count) else np.inf


@njit(cache=True, error_model="numpy")
def directed_cuts(blocks, forces, live, z, cone_mu, cut_factor, cut_lin, cut_const, pairs, directions, mu):
    """An earlier sample's SOC-RLT certificate (cone_mu, for the cones of the same touched balls,
    cone_constraints) as plain cuts at z, with the cones' directions held fixed: a dual of
    N + pairs + touched multipliers instead of N + pairs (d + 1) (measured on a 100 Hz dyad: a
    warm certificate in about 140 us instead of 750 us). Returns (products, count): the products
    come first, then one t_i >= 0 per touched ball; mu gets multipliers with the same Lagrangian
    as cone_mu at z (_certificate starts from them), directions the unit w of each product.

    The cone of (i, j) with multipliers (lam, w) adds -t_i(z') (lam r_j - w . u_j(z')) to the
    Lagrangian. With w = |w| w_hat that is |w| times the cut -t_i (r_j - w_hat . u_j) <= 0 (the
    product of t_i >= 0 with ball j's tangent half-space whose normal is w_hat) plus
    (lam - |w|) r_j times -t_i <= 0, the tangent half-space itself (a product with 1). Valid on
    the feasible set whatever w_hat, so every bound from them is valid."""
    n, d, m = blocks.shape
    touched = np.zeros(n, dtype=np.bool_)
    offset, normal = np.zeros(n), np.zeros((n, m))
    _tangent_planes(blocks, forces, live, z, touched, offset, normal)
    spare = np.zeros(n)                 # sum_j (lam - |w|) r_j of each touched ball's cones
    u = np.empty(d)
    second = np.zeros(m)
    count = 0
    for i in range(n):
        mu[i] = cone_mu[i]
        for j in range(n):
            if not touched[i] or j == i or not live[j] or count == CONES:
                continue
            head = n + count * (d + 1)
            size = 0.0
            for c in range(d):
                size += cone_mu[head + 1 + c] ** 2
            size = np.sqrt(size)
            radius = _ball_radius(forces, j)
            if size > 0.0:
                for c in range(d):
                    directions[count, c] = cone_mu[head + 1 + c] / size
            else:                       # no direction carried: ball j's outward normal at A_j z
                _contact_force(blocks, j, z, u)
                length = 0.0
                for c in range(d):
                    u[c] -= 0.5 * forces[j, c]
                    length += u[c] ** 2
                for c in range(d):
                    directions[count, c] = u[c] / np.sqrt(length) if length > 0.0 else (1.0 if c == 0 else 0.0)
            # the second factor r_j - w_hat . (A_j z' - f_j/2) = b0 + b . z'
            b0 = radius
            for c in range(d):
                b0 += 0.5 * directions[count, c] * forces[j, c]
            for p in range(m):
                second[p] = 0.0
                for c in range(d):
                    second[p] -= blocks[j, c, p] * directions[count, c]
            _store_product(offset[i], normal[i], b0, second, count, cut_factor, cut_lin, cut_const)
            pairs[count, 0], pairs[count, 1] = i, j
            mu[n + count] = size
            spare[i] += max(cone_mu[head] - size, 0.0) * radius
            count += 1
    pieces = count
    for i in range(n):
        if not touched[i]:
            continue
        second[:] = 0.0              # -t_i <= 0: the product of t_i with 1
        _store_product(offset[i], normal[i], 1.0, second, count, cut_factor, cut_lin, cut_const)
        pairs[count, 0], pairs[count, 1] = i, -1
        mu[n + count] = spare[i]
        count += 1
    return pieces, count


@njit(cache=True, error_model="numpy")
def _cones_from_cuts(forces, pairs, pieces, count, directions, mu, cone_mu):
    """The cone multipliers with the Lagrangian of the directed cuts' mu (directed_cuts): w =
    mu_cut w_hat, and each touched ball's t_i multiplier shared out over its cones' lam."""
    n, d = forces.shape
    cones_of = np.zeros(n)
    own = np.zeros(n)                   # each touched ball's multiplier of -t_i <= 0
    for c in range(pieces):
        cones_of[pairs[c, 0]] += 1.0
    for k in range(pieces, count):
        own[pairs[k, 0]] = mu[n + k]
    for i in range(n):
        cone_mu[i] = mu[i]
    for c in range(pieces):
        i, j = pairs[c, 0], pairs[c, 1]
        radius = _ball_radius(forces, j)
        head = n + c * (d + 1)
        cone_mu[head] = mu[n + c] + (own[i] / (cones_of[i] * radius) if radius > 0.0 else 0.0)
        for a in range(d):
            cone_mu[head + 1 + a] = mu[n + c] * directions[c, a]


@njit(cache=True, error_model="numpy")
def _directed_certificate(blocks, forces, live, z, value, cone_mu, work, gap):
    """The certificate with the cones of cone_mu as directed cuts at z (directed_cuts, then
    _certificate warm from their multipliers); where it proves z, cone_mu gets its multipliers
    as cones. work: the cuts' store, pairs, directions and multipliers. Returns the bound."""
    cut_factor, cut_lin, cut_const, pairs, directions, mu = work
    pieces, count = directed_cuts(blocks, forces, live, z, cone_mu, cut_factor, cut_lin, cut_const, pairs, directions,
                                  mu)
    proof = _certificate(blocks, forces, live, z, value, (cut_factor, cut_lin, cut_const), count, pairs, mu, True, gap)
    if _closes(proof, value, gap):
        _cones_from_cuts(forces, pairs, pieces, count, directions, mu, cone_mu)
    return proof


# nogil: the chunks of one log may run in threads at once (pipeline.py)
@njit(cache=True, error_model="numpy", nogil=True)
def certify_open(blocks, forces, open_index, carry, root_bound, root_candidate, nodes, gap):
    """Certify the open samples of one group, in order.

    blocks (N, d, m); forces (S, N, d) normalised; open_index (K,) the samples to work on;
    carry (K,) True where an open sample continues the trial of the previous open one (no gap in
    the data since): that one's local maxima and certificate are carried over; root_bound (S,) and
    root_candidate (S, m) from the batched relaxation. Returns z (K, m), bound (K,), nodes (K,) and
    kkt (K,), True where z is a verified KKT point (a certificate closed at the local maximum that
    the follow or ascent reached; not tracked through a tree).

    Each sample first follows the previous optimum (_follow) and tries the certificate with the
    tangent cuts there (_certificate), then the one with the cones (first where the previous
    sample was proven by them): the previous cones as directed cuts (_directed_certificate),
    then the full cone path (_cone_certificate; not for CONE_RETRY samples after it failed);
    where none closes, a full search: local ascents from every carried maximum (or the root's
    candidate and a spread of directions), then branch and bound.
    """
    n, d, m = blocks.shape
    k_open = open_index.shape[0]
    out_z = np.zeros((k_open, m))
    out_bound = np.zeros(k_open)
    out_nodes = np.zeros(k_open, dtype=np.int64)
    out_kkt = np.zeros(k_open, dtype=np.bool_)
    pool = np.zeros((POOL, m))
    pool_size = 0
    fresh = np.zeros((POOL, m))
    live = live_contacts_of(blocks)
    point = np.empty(m)
    cut_factor = np.zeros((CUTS, m, 2))
    cut_lin = np.zeros((CUTS, m))
    cut_const = np.zeros(CUTS)
    pairs = np.zeros((CUTS, 2), dtype=np.int64)
    last_pairs = np.zeros((CUTS, 2), dtype=np.int64)
    last_ncut = -1
    cut_mu = np.zeros(n + CUTS)
    cone_mu = np.zeros(n + CONES * (d + 1))
    directed = (np.zeros((CONES + n, m, 2)), np.zeros((CONES + n, m)), np.zeros(CONES + n),
                np.zeros((CONES + n, 2), dtype=np.int64), np.zeros((CONES, d)), np.zeros(n + CONES + n))
    touched = np.zeros(n, dtype=np.bool_)
    cone_touched = np.zeros(n, dtype=np.bool_)
    offset, normal = np.zeros(n), np.zeros((n, m))
    cone_ready = False    # cone_mu holds a certificate of the previous sample for cone_touched
    by_cones = False      # the previous sample was proven by the cones
    cone_skip = 0
    for k in range(k_open):
        s = open_index[k]
        f = forces[s]
        carried = carry[k] and pool_size > 0
        # first the previous sample's optimum, polished on this one, and the cuts at it: where
        # those certify it (most samples of a trial), no other start and no tree is needed
        best = pool[0].copy() if carried else root_candidate[s].copy()
        best_value, kkt = _follow(blocks, f, live, best) if carried else _ascend(blocks, f, live, best)
        bound = root_bound[s]
        # the cones cost more than the cuts: they come first only after a sample they proved
        cones_first = carry[k] and by_cones
        for stage in range(2 if best_value > 0.0 else 0):
            if _closes(bound, best_value, gap):
                break
            if (stage == 0) != cones_first:
                ncut = tangent_cuts(blocks, f, live, best, cut_factor, cut_lin, cut_const, pairs)
                reuse = carry[k] and ncut == last_ncut and np.all(pairs[:ncut] == last_pairs[:ncut])
                bound = min(bound, _certificate(blocks, f, live, best, best_value, (cut_factor, cut_lin, cut_const),
                                                ncut, pairs, cut_mu, reuse, gap))
                last_ncut = ncut if np.all(np.isfinite(cut_mu[:n + ncut])) else -1
                last_pairs[:ncut] = pairs[:ncut]
                by_cones = False
            else:
                _tangent_planes(blocks, f, live, best, touched, offset, normal)
                same = carry[k] and np.all(touched == cone_touched)
                reuse = same and cone_ready
                # after the cones failed, the next CONE_RETRY samples try only the cheap directed cuts
                skip = same and cone_skip > 0
                if skip:
                    cone_skip -= 1
                if skip and not reuse:
                    continue
                # first the previous cones as cuts in their directions (a smaller dual)
                proof = _directed_certificate(blocks, f, live, best, best_value, cone_mu, directed, gap) if reuse \
                    else np.inf
                proven = _closes(proof, best_value, gap)
                if skip and not proven:
                    bound = min(bound, proof)
                    continue
                if not proven:
                    proof = min(proof, _cone_certificate(blocks, f, live, best, best_value, cone_mu, reuse, gap))
                    proven = _closes(proof, best_value, gap)
                cone_skip = 0 if proven else (cone_skip if skip else CONE_RETRY)
                bound = min(bound, proof)
                cone_touched[:] = touched
                cone_ready = np.isfinite(proof) and np.all(np.isfinite(cone_mu))
                by_cones = proven
                if not proven:
                    break   # the cones hold every tangent cut (all pairs fit in CONES on 4 pads): so do the cuts
        if _closes(bound, best_value, gap):
            pool[0] = best
            pool_size = max(pool_size, 1)
            out_z[k] = best
            out_bound[k] = max(bound, best_value)
            out_kkt[k] = kkt
            continue
        # the full search: ascents from the other carried maxima (or from the root's candidate
        # and a spread of directions), then branch and bound. With carried maxima the root's
        # candidate adds nothing (measured on a 100 Hz dyad: its ascents took 0.15 s, and the
        # trees 34,893 nodes without them, 35,138 with), the less so after lite root steps
        fresh_size = _remember(fresh, 0, best, best_value) if best_value > 0.0 else 0
        starts = pool[1:pool_size].copy() if carried else _start_points(blocks, f, n + 2 * m)
        for j in range(0 if carried else -1, starts.shape[0]):
            if j < 0:
                point[:] = root_candidate[s]
                value, _ = _ascend(blocks, f, live, point)
            elif carried:
                # the other carried maxima only seed the tree's incumbents: one that Newton does
                # not follow is taken as its boundary point, not polished (measured on a 20 s
                # dyad: polishing them cost 0.28 s for 1% fewer nodes)
                point[:] = starts[j]
                value, _ = _follow(blocks, f, live, point, 0)
            else:
                _ray(blocks, f, starts[j], point)
                value, _ = _ascend(blocks, f, live, point)
            if value > 0.0:
                fresh_size = _remember(fresh, fresh_size, point, value)
            if value > best_value:
                best_value = value
                for p in range(m):
                    best[p] = point[p]
        spent = 0
        if not _closes(bound, best_value, gap):
            best_value, bound, spent, fresh_size = branch_and_bound(blocks, f, best, best_value, bound,
                                                                    (nodes + 1) // 2, gap, fresh, fresh_size)
            if not _closes(bound, best_value, gap) and nodes > spent:
                # the early cuts can shape a tree that does not close: the rest of the budget
                # goes to a tree without them
                best_value, again, more, fresh_size = branch_and_bound(blocks, f, best, best_value, bound,
                                                                       nodes - spent, gap, fresh, fresh_size, 0)
                bound, spent = min(bound, again), spent + more
        pool_size = fresh_size
        for j in range(fresh_size):
            for p in range(m):
                pool[j, p] = fresh[j, p]
        out_z[k] = best
        out_bound[k] = max(bound, best_value)
        out_nodes[k] = spent
    return out_z, out_bound, out_nodes, out_kkt


def warm_up() -> None:
    """Compile (or load from the cache) every IFDT kernel now (the relaxation, this module and
    basins.py), so that no timing includes it: a tiny two-contact planar sample."""
    from . import kernel

    kernel.warm_up()
    blocks = np.array([[[1.0], [0.0]], [[-1.0], [0.0]]])
    forces = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    certify_open(blocks, forces, np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.bool_), np.full(1, 2.0),
                 np.zeros((1, 1)), 4, 1e-6)
    from .basins import track_basins

    track_basins(blocks, forces, np.ones((1, 1)), np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.bool_))
