"""Local search on one sample: the ray to the boundary, local ascent to a KKT point, following a
local maximum from one sample to the next, and the pool of local maxima.

Everything is in normalised null-space coordinates (problem.py); the math: docs/design.md,
sections 6.2 and 6.5 ("Incumbents").
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .linalg import cholesky, matmul, solve_square
from .settings import LIVE

#: a ball the previous sample's optimum touched is off by this (relative to |z|^2) on the next
#: sample at most, at 1 kHz under sensor noise (see docs/performance.md, Following and basins: kept)
FOLLOW_ACTIVE = 5e-2
#: local maxima carried from one sample to the next
POOL = 4
#: rounds of a local ascent (ascend) at most; an np.int64, not a Python int, so that a call that
#: passes it compiles for int64, not for the literal 40 (one signature per kernel)
ASCENT_ROUNDS = np.int64(40)
#: follow's polish rounds where a point that Newton does not verify is taken as its ray point
NO_POLISH = np.int64(0)
#: Newton steps on a KKT system at most (kkt_newton)
NEWTON_STEPS = 12
#: is_local_maximum's strict flag, as np.bool_ values (a literal True or False would compile a
#: signature of its own)
STRICT, NOT_STRICT = np.bool_(True), np.bool_(False)


@njit(cache=True, error_model="numpy")
def live_contacts_of(blocks):
    """The contacts that constrain z: those whose block A_i is not zero (a zero-force contact's is).

    Parameters
    ----------
    blocks : (N, d, m) ndarray
        The contacts' blocks A_i (normalised null-space coordinates, problem.py).

    Returns
    -------
    (N,) bool ndarray
    """
    n, d, m = blocks.shape
    live = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        s = 0.0
        for a in range(d):
            for p in range(m):
                s += blocks[i, a, p] ** 2
        live[i] = s > LIVE
    return live


@njit(cache=True, error_model="numpy")
def ray_point(blocks, forces, z, out):
    """The boundary point along the ray through z (problem.ray_to_boundary for one point).

    Parameters
    ----------
    blocks : (N, d, m) ndarray
        The contacts' blocks A_i.
    forces : (N, d) ndarray
        The sample's normalised forces f_i.
    z : (m,) ndarray
        The direction (0: the point is 0).
    out : (m,) ndarray
        Filled with the boundary point t z / |z| (t the largest feasible step).

    Returns
    -------
    float
        Its squared length |f_c|^2 (normalised).
    """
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
def contact_terms(blocks, forces, z, g, v):
    """Each contact's constraint g (N,) g_i(z) = |A_i z|^2 - f_i . A_i z (<= 0 where
    feasible) and its gradient v (N, m) v_i = A_i^T (2 A_i z - f_i) at z (m,); blocks (N, d, m),
    forces (N, d).
    """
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
def kkt_newton(blocks, forces, z, active, mu):
    """Newton on the KKT system 2 z = sum_A mu_i v_i(z), g_i(z) = 0 of an active set A.

    Parameters
    ----------
    blocks, forces : ndarray
        The sample: blocks (N, d, m), forces (N, d).
    z : (m,) ndarray
        The start; updated in place.
    active : (N,) bool ndarray
        The active set A.
    mu : (N,) ndarray
        The multipliers' start; updated in place.

    Returns
    -------
    float
        The residual's norm reached (inf where the system was singular).
    """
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
    for _ in range(NEWTON_STEPS):
        contact_terms(blocks, forces, z, g, v)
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
        if not solve_square(jac, rhs):
            return np.inf
        for p in range(m):
            z[p] += rhs[p]
        for k in range(a):
            mu[index[k]] += rhs[m + k]
    return residual


@njit(cache=True, error_model="numpy")
def kkt_multipliers(v, point, active, mu):
    """Least-squares multipliers mu (N,) of 2 point = sum_A mu_i v_i over the active set
    A (active (N,) bool), v (N, m) the constraints' gradients at point (m,); False where singular.
    """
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
    if not solve_square(normal, rhs):
        return False
    for r in range(count):
        mu[index[r]] = rhs[r]
    return True


@njit(cache=True, error_model="numpy")
def tangent_step(blocks, forces, point, value, active, g, v, trial, out):
    """One projected-gradient step along the boundary: the gradient 2 z projected onto
    the tangent space of the near-active constraints, then back to the boundary along the ray,
    halving until |z|^2 grows.

    Parameters
    ----------
    blocks, forces : ndarray
        The sample: blocks (N, d, m), forces (N, d).
    point : (m,) ndarray
        The boundary point, of squared length value.
    value : float
        |point|^2.
    active : (N,) bool ndarray
        The near-active constraints.
    g, v : ndarray
        Their values (N,) and gradients (N, m) at point (contact_terms).
    trial, out : (m,) ndarray
        Scratch; out gets the new boundary point where a step gained.

    Returns
    -------
    float
        The new squared length (value where no step gained).
    """
    n, d, m = blocks.shape
    mu = np.zeros(n)
    direction = np.empty(m)
    for p in range(m):
        direction[p] = 2.0 * point[p]
    if kkt_multipliers(v, point, active, mu):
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
        reached = ray_point(blocks, forces, trial, out)
        if reached > value * (1.0 + 1e-15):
            return reached
        alpha *= 0.5
    return value


@njit(cache=True, error_model="numpy")
def concave_along(blocks, forces, z, active, mu):
    """The second-order condition at a KKT point: whether the Lagrangian's Hessian
    2 (I - sum mu_i G_i) is negative semidefinite on the tangent space of the active constraints.

    Parameters
    ----------
    blocks, forces, z : ndarray
        The sample, blocks (N, d, m) and forces (N, d), and the KKT point z (m,).
    active : (N,) bool ndarray
        Its active set.
    mu : (N,) ndarray
        Its multipliers.

    Returns
    -------
    bool
    """
    n, d, m = blocks.shape
    g = np.empty(n)
    v = np.empty((n, m))
    contact_terms(blocks, forces, z, g, v)
    # projector onto the tangent space: I - V^T (V V^T)^{-1} V over the active rows
    projector = np.eye(m)
    row = np.empty(m)
    for i in range(n):
        if not active[i]:
            continue
        # Gram-Schmidt: remove the already projected-out directions from v_i, then project it out
        for p in range(m):
            row[p] = 0.0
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
    matmul(hessian, projector, half)
    reduced = np.empty((m, m))
    matmul(projector, half, reduced)
    # its largest eigenvalue is below 1e-9 exactly where 1e-9 I - reduced is positive definite: a
    # Cholesky factorisation, not an eigensolve (see docs/performance.md, Following and basins: kept)
    for p in range(m):
        for q in range(m):
            reduced[p, q] = (1e-9 if p == q else 0.0) - reduced[p, q]
    return cholesky(reduced, half)   # half: scratch for the factor


@njit(cache=True, error_model="numpy")
def is_local_maximum(blocks, forces, trial, active, mu, moved, at_least, strict):
    """Whether trial, where Newton on the KKT system of its active set converged with
    multipliers mu, is a local maximum: feasible as it stands (its ray to the boundary does not
    shorten it), multipliers non-negative (positive where strict), and no ascent direction along the
    active surfaces.

    Parameters
    ----------
    blocks, forces : ndarray
        The sample: blocks (N, d, m), forces (N, d).
    trial : (m,) ndarray
        The point.
    active : (N,) bool ndarray
        Its active set.
    mu : (N,) ndarray
        Its multipliers.
    moved : (m,) ndarray
        Filled with trial's boundary point.
    at_least : float
        Below this squared length the point is not checked.
    strict : bool
        Whether the multipliers must be positive (else non-negative).

    Returns
    -------
    value : float
        |moved|^2.
    local_maximum : bool
    """
    n, m = active.shape[0], trial.shape[0]
    reached = ray_point(blocks, forces, trial, moved)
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
        positive = concave_along(blocks, forces, moved, active, mu)
    return reached, positive


@njit(cache=True, error_model="numpy")
def ascend(blocks, forces, live, z, steps):
    """Polish a feasible point to a nearby local maximum (a KKT point).

    Each round takes the constraints active to a tolerance and tries Newton on their KKT system
    (quadratic convergence once that set is right); where Newton does not land on a better feasible
    point, a projected-gradient step along the boundary moves on instead.

    Parameters
    ----------
    blocks, forces, live : ndarray
        The sample's blocks (N, d, m), forces (N, d) and live contacts (N,) bool.
    z : (m,) ndarray
        The start; replaced by the best feasible point seen, never a worse one.
    steps : int
        Rounds at most (ASCENT_ROUNDS).

    Returns
    -------
    value : float
        |z|^2 (normalised).
    kkt : bool
        Whether z is a KKT point: Newton converged on its active set, multipliers non-negative,
        every constraint met.
    """
    n, d, m = blocks.shape
    best = np.empty(m)
    value = ray_point(blocks, forces, z, best)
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
        contact_terms(blocks, forces, point, g, v)
        count = 0
        for i in range(n):
            active[i] = live[i] and g[i] >= -1e-3 * value
            count += active[i]
        if count <= m and kkt_multipliers(v, point, active, mu):
            for p in range(m):
                trial[p] = point[p]
            if kkt_newton(blocks, forces, trial, active, mu) <= 1e-10:
                reached, positive = is_local_maximum(blocks, forces, trial, active, mu, moved, value * (1.0 - 1e-14),
                                                   NOT_STRICT)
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
        reached = tangent_step(blocks, forces, point, value, active, g, v, trial, moved)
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
def follow(blocks, forces, live, z, polish):
    """Follow a local maximum of the previous sample to this one.

    Newton on the KKT system of the balls it touched, from where it was (its active set rarely
    changes from one sample to the next, while the tolerance-based guess of ascend from its
    boundary point often misses one under sensor noise); a ball it has left is dropped; where that
    does not land on a verified KKT point, the polish of ascend.

    Parameters
    ----------
    blocks, forces, live : ndarray
        The sample's blocks (N, d, m), forces (N, d) and live contacts (N,) bool.
    z : (m,) ndarray
        The previous local maximum; replaced by the point reached.
    polish : int
        Rounds of ascend at most where Newton does not verify a KKT point (0: its ray point only).

    Returns
    -------
    value : float
        |z|^2 (normalised).
    kkt : bool
        Whether z is a verified KKT point.
    """
    n, d, m = blocks.shape
    g = np.empty(n)
    v = np.empty((n, m))
    contact_terms(blocks, forces, z, g, v)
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
    # fail: it is dropped and Newton runs again, far cheaper than the polish (see
    # docs/performance.md, Following and basins: kept)
    while 0 < count <= m and kkt_multipliers(v, trial, active, mu):
        worst = -1
        if kkt_newton(blocks, forces, trial, active, mu) <= 1e-10:
            reached, positive = is_local_maximum(blocks, forces, trial, active, mu, moved, -np.inf, STRICT)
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
    ray_point(blocks, forces, z, trial)
    for p in range(m):
        z[p] = trial[p]
    return ascend(blocks, forces, live, z, polish)


@njit(cache=True, error_model="numpy")
def remember(pool, size, z, value):
    """Keep the best distinct local maxima in pool (P, m), best first.

    Parameters
    ----------
    pool : (P, m) ndarray
        The pool, size rows used.
    size : int
        Rows used.
    z : (m,) ndarray
        A local maximum, of squared length value.
    value : float
        |z|^2.

    Returns
    -------
    int
        The new size (z joins where it is new and among the best P).
    """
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
def start_points(blocks, forces, count):
    """Cold-start directions (count, m) at most: each contact's own force direction
    A_i^T f_i, then the +- basis vectors; blocks (N, d, m), forces (N, d).
    """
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
