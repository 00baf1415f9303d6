"""Certification where the Shor relaxation is not tight, entirely in compiled code.

For every sample the root relaxation left open, one numba call runs, with no Python per node:

1. **Incumbents.** The previous sample's local maxima (consecutive samples at 100 Hz-1 kHz are
   nearly the same problem), or on a cold start a spread of directions (each contact's own force
   direction, the basis vectors), are pushed to the boundary along their ray and polished by a
   local ascent: Newton's method on the KKT system of the constraints active there, with the
   active set adjusted until the multipliers are positive and every other constraint holds.
2. **Branch and bound** on the Shor dual (relaxation.py). Where the root's multipliers leave
   M - I singular along some direction v, a slab l <= v . z <= u implies the valid quadratic
   constraint (v . z - l)(v . z - u) <= 0, whose multiplier adds curvature exactly along v. Nodes
   are cut into slabs along their least-curved direction, best bound first. Each node's dual runs
   the barrier path of kernel.py (log det term, dual polish, corner snap) from mu = 2 at barrier
   weight NODE_TAU_START; every iterate with M - I positive definite gives a valid bound, so a
   node stops as soon as its bound falls below the best point (pruned). The largest of the open
   nodes' bounds, the pruned ones' and the best point's value is the proven bound.

Constraints are kept as g_k(z) = |F_k^T z|^2 - c_k . z + e_k <= 0 with their rank factors F_k
(A_k^T for a contact, v for a slab), so the barrier Hessian costs O(rank^2 m) per pair instead of
full matrix products. Everything is in normalised null-space coordinates (problem.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernel import _cholesky, _solve_sample, _solve_square
from .relaxation import FLOOR, POLISH_BELOW, TAU_FACTOR

#: a node's bound is needed to well within the certificate's gap (1e-6), not to the root's 1e-10
NODE_PATH_GAP = 1e-8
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
#: the middle piece of a slab cut around the best point spans this share of the slab's width
TRISECT = 1.0 / 64.0
#: local maxima carried from one sample to the next
POOL = 4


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
        row = projector @ v[i]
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
    reduced = projector @ hessian @ projector
    return np.linalg.eigvalsh(reduced)[m - 1] <= 1e-9


@njit(cache=True, error_model="numpy")
def _ascend(blocks, forces, live, z, steps=40):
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
                reached = _ray(blocks, forces, trial, moved)
                length = 0.0
                for p in range(m):
                    length += trial[p] ** 2
                if reached >= value * (1.0 - 1e-14):
                    # a local maximum: feasible as it stands (the ray did not shorten it),
                    # multipliers non-negative, and no ascent direction along the active surfaces
                    positive = reached >= length * (1.0 - 1e-9)
                    for i in range(n):
                        if active[i] and mu[i] < 0.0:
                            positive = False
                    if positive:
                        positive = _concave_along(blocks, forces, moved, active, mu)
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
def _factor_matrix(factor, rank, count, mu, m, shifted, low):
    """M - I = sum_k mu_k F_k F_k^T - I and its Cholesky factor; False if not positive definite."""
    for p in range(m):
        for q in range(m):
            shifted[p, q] = -1.0 if p == q else 0.0
    for k in range(count):
        if mu[k] == 0.0:
            continue
        for r in range(rank[k]):
            for p in range(m):
                fp = mu[k] * factor[k, p, r]
                for q in range(m):
                    shifted[p, q] += fp * factor[k, q, r]
    return _cholesky(shifted, low)


@njit(cache=True, error_model="numpy")
def _node_bound(factor, rank, lin, const, live, count, m, mu, prune_below, y, blocks, forces, candidate):
    """Shor bound of a node by the Newton path of kernel.py (log det barrier, dual polish, corner
    snap), stopped early once the bound is below prune_below; mu and y are filled in place,
    candidate gets the boundary point of y. Returns (bound, candidate's squared length)."""
    gram = np.zeros((count, m, m))
    for k in range(count):
        for r in range(rank[k]):
            for p in range(m):
                for q in range(m):
                    gram[k, p, q] += factor[k, p, r] * factor[k, q, r]
    work_mm = np.empty((2, m, m))
    work_m = np.empty((3, m))
    work_nm = np.empty((2, count, m))
    work_nn = np.empty((2, count, count))
    work_n = np.empty((3, count))
    mus = np.empty(count)
    phi, _ = _solve_sample(gram, lin[:count], const[:count], live[:count], NODE_STEPS, NODE_PATH_GAP, FLOOR,
                           TAU_FACTOR, NODE_TAU_START, POLISH_BELOW, True, mus, y, work_mm, work_m, work_nm, work_nn,
                           work_n, prune_below)
    for k in range(count):
        mu[k] = mus[k]
    return phi, _ray(blocks, forces, y, candidate)


@njit(cache=True, error_model="numpy")
def _split_direction(factor, rank, count, mu, m, slab_dir, slab_lo, slab_hi, nslab, radius, out):
    """The least-curved direction of M - I that is not cut thin already in this node."""
    shifted = np.empty((m, m))
    low = np.empty((m, m))
    _factor_matrix(factor, rank, count, mu, m, shifted, low)   # shifted = M - I even where not definite
    if not np.all(np.isfinite(shifted)):
        for p in range(m):
            out[p] = 1.0 if p == 0 else 0.0
        return
    _, vectors = np.linalg.eigh(shifted)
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
def _load_node(blocks, forces, live_contacts, slab_dir, slab_lo, slab_hi, nslab, factor, rank, lin, const, live):
    """The constraint store of a node: the contacts, then its slabs; returns the count."""
    n, d, m = blocks.shape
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
    for j in range(nslab):
        k = n + j
        rank[k] = 1
        live[k] = True
        const[k] = slab_lo[j] * slab_hi[j]
        for p in range(m):
            factor[k, p, 0] = slab_dir[j, p]
            for a in range(1, factor.shape[2]):
                factor[k, p, a] = 0.0
            lin[k, p] = (slab_lo[j] + slab_hi[j]) * slab_dir[j, p]
    return n + nslab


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
def branch_and_bound(blocks, forces, best, best_value, root_bound, root_mu, root_y, nodes, gap, pool, pool_size):
    """Tighten one normalised sample's bound and improve its point.

    blocks (N, d, m), forces (N, d), best (m,) a feasible point (updated in place), root_bound a
    proven bound with root_mu (N,) its multipliers and root_y (m,) its maximiser. Local maxima
    found go into pool (POOL, m).
    Returns (best value, proven bound <= root_bound, nodes spent, pool size).
    """
    n, d, m = blocks.shape
    slabs = 2 * m
    capacity = nodes + 4
    kmax = n + slabs
    node_dir = np.zeros((capacity, slabs, m))
    node_lo = np.zeros((capacity, slabs))
    node_hi = np.zeros((capacity, slabs))
    node_n = np.zeros(capacity, dtype=np.int64)
    node_y = np.zeros((capacity, m))        # where a new slab is cut: at the node maximiser y
    node_split = np.zeros((capacity, m))
    keys = np.empty(capacity)
    items = np.empty(capacity, dtype=np.int64)
    factor = np.zeros((kmax, m, d))
    rank = np.zeros(kmax, dtype=np.int64)
    lin = np.zeros((kmax, m))
    const = np.zeros(kmax)
    live = np.zeros(kmax, dtype=np.bool_)
    live_contacts = live_contacts_of(blocks)
    radius = np.sqrt(max(root_bound, 0.0)) * (1.0 + 1e-9)   # |z| <= radius on the feasible set
    candidate = np.empty(m)
    mu = np.zeros(kmax)
    y = np.empty(m)

    # the root: the batched relaxation's multipliers and maximiser, or solved again if those broke down
    count = _load_node(blocks, forces, live_contacts, node_dir[0], node_lo[0], node_hi[0], 0, factor, rank, lin,
                       const, live)
    spent = 0
    usable = np.all(np.isfinite(root_mu)) and np.all(np.isfinite(root_y))
    for k in range(n):
        mu[k] = root_mu[k] if usable else 0.0
    for p in range(m):
        y[p] = root_y[p] if usable else 0.0
    if not usable:
        bound, value = _node_bound(factor, rank, lin, const, live, count, m, mu, -np.inf, y, blocks, forces,
                                   candidate)
        spent = 1
        if not np.isfinite(bound):
            return best_value, root_bound, spent, pool_size
        root_bound = min(root_bound, bound)
        if value > best_value:
            best_value, pool_size = _improve(blocks, forces, live_contacts, candidate, best, best_value, pool,
                                             pool_size)
    for p in range(m):
        node_y[0, p] = y[p]
    _split_direction(factor, rank, count, mu, m, node_dir[0], node_lo[0], node_hi[0], 0, radius, node_split[0])
    size = _heap_push(keys, items, 0, root_bound, 0)
    used = 1
    pruned = -np.inf
    cuts = np.empty(2)
    while size > 0 and spent < nodes and used + 3 <= capacity:
        top = keys[0]
        if top - best_value <= gap * max(top, 1e-12):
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
        # where to cut: an existing slab around the best point if it lies inside (a narrow middle
        # piece that closes at once and two outer pieces without it), else in halves; a new slab at
        # the maximiser
        if existing >= 0:
            lower, upper = node_lo[parent, existing], node_hi[parent, existing]
            inside = 0.0
            for p in range(m):
                inside += node_dir[parent, existing, p] * best[p]
            margin = TRISECT * (upper - lower)
            if best_value > 0.0 and lower + 2.0 * margin < inside < upper - 2.0 * margin:
                cuts[0], cuts[1], pieces = inside - margin, inside + margin, 3
            else:
                cuts[0], pieces = 0.5 * (lower + upper), 2
        else:
            lower, upper = -radius, radius
            cuts[0], pieces = min(max(at, -0.9 * radius), 0.9 * radius), 2
        for side in range(pieces):
            child = used
            used += 1
            k_slabs = node_n[parent]
            for j in range(k_slabs):
                node_lo[child, j] = node_lo[parent, j]
                node_hi[child, j] = node_hi[parent, j]
                for p in range(m):
                    node_dir[child, j, p] = node_dir[parent, j, p]
            low_end = lower if side == 0 else cuts[side - 1]
            high_end = upper if side == pieces - 1 else cuts[side]
            if existing >= 0:
                node_lo[child, existing] = low_end
                node_hi[child, existing] = high_end
            else:
                norm = 0.0
                for p in range(m):
                    norm += direction[p] ** 2
                norm = np.sqrt(norm)
                for p in range(m):
                    node_dir[child, k_slabs, p] = direction[p] / norm
                node_lo[child, k_slabs] = low_end
                node_hi[child, k_slabs] = high_end
                k_slabs += 1
            node_n[child] = k_slabs
            count = _load_node(blocks, forces, live_contacts, node_dir[child], node_lo[child], node_hi[child],
                               k_slabs, factor, rank, lin, const, live)
            prune_below = best_value * (1.0 + PRUNE_SHARE * gap)
            bound, value = _node_bound(factor, rank, lin, const, live, count, m, mu, prune_below, y, blocks, forces,
                                       candidate)
            spent += 1
            for p in range(m):
                node_y[child, p] = y[p]
            if value > best_value * (1.0 + 1e-12):
                best_value, pool_size = _improve(blocks, forces, live_contacts, candidate, best, best_value, pool,
                                                 pool_size)
            if not bound <= top:   # a child lies inside its parent (and NaN counts as no better)
                bound = top
            if bound > prune_below:
                _split_direction(factor, rank, count, mu, m, node_dir[child], node_lo[child], node_hi[child],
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
def certify_open(blocks, forces, open_index, follows, root_bound, root_candidate, root_mu, root_y, nodes, gap):
    """Certify the open samples of one group, in order.

    blocks (N, d, m); forces (S, N, d) normalised; open_index (K,) the samples to work on;
    follows (K,) True where an open sample directly follows the previous open one (its local
    maxima are carried over); root_bound (S,), root_candidate (S, m), root_mu (S, N) and
    root_y (S, m) from the batched relaxation. Returns z (K, m), bound (K,), nodes (K,).
    """
    n, d, m = blocks.shape
    k_open = open_index.shape[0]
    out_z = np.zeros((k_open, m))
    out_bound = np.zeros(k_open)
    out_nodes = np.zeros(k_open, dtype=np.int64)
    pool = np.zeros((POOL, m))
    pool_size = 0
    fresh = np.zeros((POOL, m))
    live = live_contacts_of(blocks)
    point = np.empty(m)
    for k in range(k_open):
        s = open_index[k]
        f = forces[s]
        best = root_candidate[s].copy()
        best_value = 0.0
        for p in range(m):
            best_value += best[p] * best[p]
        fresh_size = 0
        if best_value > 0.0:
            best_value, _ = _ascend(blocks, f, live, best)
            fresh_size = _remember(fresh, fresh_size, best, best_value)
        # starts: the previous sample's local maxima, else a spread of directions
        if follows[k] and pool_size > 0:
            starts = pool[:pool_size].copy()
        else:
            starts = _start_points(blocks, f, n + 2 * m)
        for j in range(starts.shape[0]):
            _ray(blocks, f, starts[j], point)
            value, _ = _ascend(blocks, f, live, point)
            if value > 0.0:
                fresh_size = _remember(fresh, fresh_size, point, value)
            if value > best_value:
                best_value = value
                for p in range(m):
                    best[p] = point[p]
        bound = root_bound[s]
        spent = 0
        if bound - best_value > gap * max(bound, 1e-12):
            best_value, bound, spent, fresh_size = branch_and_bound(blocks, f, best, best_value, bound, root_mu[s], root_y[s],
                                                                    nodes, gap, fresh, fresh_size)
        pool_size = fresh_size
        for j in range(fresh_size):
            for p in range(m):
                pool[j, p] = fresh[j, p]
        out_z[k] = best
        out_bound[k] = max(bound, best_value)
        out_nodes[k] = spent
    return out_z, out_bound, out_nodes


def warm_up() -> None:
    """Compile (or load from the cache) every IFDT kernel now (the relaxation, this module and
    basins.py), so that no timing includes it: a tiny two-contact planar sample."""
    from . import kernel

    kernel.warm_up()
    blocks = np.array([[[1.0], [0.0]], [[-1.0], [0.0]]])
    forces = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    certify_open(blocks, forces, np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.bool_), np.full(1, 2.0),
                 np.zeros((1, 1)), np.full((1, 2), 2.0), np.zeros((1, 1)), 4, 1e-6)
    from .basins import track_basins

    track_basins(blocks, forces, np.ones((1, 1)), np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.bool_))
