"""Other local maxima of each sample: the runner-up basin and where the optimum jumps basin.

A sample can have several local maxima (KKT points where the local ascent ends), and along a
trial the global one can change basin while the forces move smoothly. The previous sample's
local maxima, followed to this one, follow their basins; a cold multi-start at every restart and
every REFRESH samples finds basins that appear. The math: docs/design.md, section 6.6.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .local import (ASCENT_ROUNDS, NOT_STRICT, POOL, ascend, contact_terms, follow, is_local_maximum, kkt_multipliers,
                    kkt_newton, live_contacts_of, ray_point, remember, start_points, tangent_step)

#: two local maxima closer than this fraction of the optimum's length are the same basin
BASIN_TOL = 1e-3
#: the previous optimum, moved to this sample's boundary, this close (relative) to this sample's
#: optimum is in its basin without an ascent (sensor noise moves the optimum ~1% per sample at 1 kHz)
NEAR = 5e-2
#: where the follow from the previous optimum ends without a verified KKT point, the optimum still
#: counts as switched if that end is farther than JUMP (relative) and within CLOSE of its value
JUMP, CLOSE = 0.1, 0.05
#: a cold multi-start every this many samples (and at each restart) looks for new basins
REFRESH = 50
#: corner_ascend (wrench problems' cold starts): Newton on the balls within CORNER_BALLS (relative
#: to |z|^2) of the point once a step along the boundary gains less than CORNER_SLOW (relative),
#: and then every CORNER_EVERY steps (see docs/performance.md, Wrench contacts)
CORNER_BALLS, CORNER_SLOW, CORNER_EVERY = 0.25, 0.05, 3
#: after a switch, the new basin is followed back through at most this many samples
BACK = 1000


@njit(cache=True, error_model="numpy")
def _length(a):
    s = 0.0
    for p in range(a.shape[0]):
        s += a[p] ** 2
    return np.sqrt(s)


@njit(cache=True, error_model="numpy")
def _distance(a, b):
    s = 0.0
    for p in range(a.shape[0]):
        s += (a[p] - b[p]) ** 2
    return np.sqrt(s)


@njit(cache=True, error_model="numpy")
def corner_newton(blocks, forces, live, point, value, g, v, out):
    """Newton on the KKT system of the balls near a boundary point; where its point leaves another
    ball, that ball joins the set, and where a multiplier is negative inside every ball, its ball
    leaves it (an active-set method).

    Parameters
    ----------
    blocks : (N, d, m) ndarray
        The contacts' blocks A_i; forces (N, d) the sample's normalised forces, live (N,) bool
        its live contacts (local.live_contacts_of).
    point, value : (m,) ndarray, float
        A boundary point and |point|^2.
    g, v : ndarray
        The constraints' values (N,) and gradients (N, m) at point (local.contact_terms).
    out : (m,) ndarray
        Filled with the local maximum where one is found.

    Returns
    -------
    value : float
        |out|^2 where found, else 0.
    found : bool
        Whether out is a verified local maximum at least as long as point.
    """
    n, d, m = blocks.shape
    active = np.zeros(n, dtype=np.bool_)
    count = 0
    for i in range(n):
        active[i] = live[i] and g[i] >= -CORNER_BALLS * value
        count += active[i]
    mu = np.zeros(n)
    trial = np.empty(m)
    left = np.empty(n)
    scratch = np.empty((n, m))
    for _ in range(n + 1):
        if count == 0 or count > m or not kkt_multipliers(v, point, active, mu):
            break
        for p in range(m):
            trial[p] = point[p]
        if kkt_newton(blocks, forces, trial, active, mu) > 1e-10:
            break
        reached, positive = is_local_maximum(blocks, forces, trial, active, mu, out, -np.inf, NOT_STRICT)
        if positive and reached >= value:
            return reached, True
        contact_terms(blocks, forces, trial, left, scratch)
        worst = -1          # the ball the Newton point leaves farthest joins the set
        for i in range(n):
            if live[i] and not active[i] and left[i] > 0.0 and (worst < 0 or left[i] > left[worst]):
                worst = i
        if worst >= 0:
            active[worst] = True
            count += 1
            continue
        for i in range(n):
            if active[i] and mu[i] < 0.0 and (worst < 0 or mu[i] < mu[worst]):
                worst = i
        if worst < 0:
            break
        active[worst] = False
        count -= 1
    return 0.0, False


@njit(cache=True, error_model="numpy")
def corner_ascend(blocks, forces, live, z, steps):
    """A local maximum from a cold start, for wrench problems: steps along the boundary
    (local.tangent_step) and, once they slow down, corner_newton.

    A wrench problem's local maxima are corners of several balls, which local.ascend reaches only
    after tens of rounds that zig-zag from ball to ball, each with a Newton that fails (see
    docs/performance.md, Wrench contacts).

    Parameters
    ----------
    blocks : (N, d, m) ndarray
        The contacts' blocks A_i; forces (N, d) the sample's normalised forces, live (N,) bool
        its live contacts.
    z : (m,) ndarray
        The start; replaced by the local maximum found, else by the last boundary point.
    steps : int
        Steps along the boundary at most.

    Returns
    -------
    value, kkt : float, bool
        |z|^2 (normalised), and whether z is a verified local maximum.
    """
    n, m = blocks.shape[0], z.shape[0]
    point = np.empty(m)
    value = ray_point(blocks, forces, z, point)
    g = np.empty(n)
    v = np.empty((n, m))
    active = np.zeros(n, dtype=np.bool_)
    trial = np.empty(m)
    moved = np.empty(m)
    gain = np.inf
    since = CORNER_EVERY
    kkt = False
    for _ in range(steps if value > 0.0 else 0):
        contact_terms(blocks, forces, point, g, v)
        if gain <= CORNER_SLOW and since >= CORNER_EVERY:
            since = 0
            reached, kkt = corner_newton(blocks, forces, live, point, value, g, v, moved)
            if kkt:
                break
        since += 1
        for i in range(n):
            active[i] = live[i] and g[i] >= -1e-9 * value
        reached = tangent_step(blocks, forces, point, value, active, g, v, trial, moved)
        if not reached > value:
            break
        gain = reached / value - 1.0
        value = reached
        for p in range(m):
            point[p] = moved[p]
    if value > 0.0 and not kkt:
        contact_terms(blocks, forces, point, g, v)
        reached, kkt = corner_newton(blocks, forces, live, point, value, g, v, moved)
    if kkt:
        value = reached
        for p in range(m):
            point[p] = moved[p]
    for p in range(m):
        z[p] = point[p]
    return value, kkt


@njit(cache=True, error_model="numpy")
def _follow_back(blocks, forces, best, restart, live, k, optimum, runner_up):
    """After a switch at sample k, follow the new optimum's basin back through the samples before
    it, where it was a runner-up (found only once it won): each earlier sample's runner-up is at
    least that basin's local maximum. Stops where the basin ends or merges with the optimum."""
    m = optimum.shape[0]
    point = optimum.copy()
    moved = np.empty(m)
    for j in range(k - 1, max(k - BACK, 0) - 1, -1):
        if restart[j + 1]:
            break
        ray_point(blocks, forces[j], point, moved)
        reached, kkt = ascend(blocks, forces[j], live, moved, ASCENT_ROUNDS)
        if not kkt:
            break
        value = 0.0
        for p in range(m):
            value += best[j, p] ** 2
        if _distance(moved, best[j]) <= BASIN_TOL * np.sqrt(value) or reached > value:
            break
        if not reached <= runner_up[j]:
            runner_up[j] = reached
        for p in range(m):
            point[p] = moved[p]


# nogil: the chunks of one log may run in threads at once (pipeline.py)
@njit(cache=True, error_model="numpy", nogil=True)
def track_basins(blocks, forces, best, restart, exact, state=None):
    """The runner-up and basin switches of one group of normalised samples, in order
    (docs/design.md, section 6.6).

    Parameters
    ----------
    blocks : (N, d, m) ndarray
        The group's blocks A_i.
    forces : (S, N, d) ndarray
        The group's normalised forces.
    best : (S, m) ndarray
        Each sample's best feasible point; replaced by its polished local maximum where that is
        better.
    restart : (S,) bool ndarray
        True where a sample does not follow the previous one.
    exact : (S,) bool ndarray
        True where best is a verified KKT point already (a tight root relaxation ends on one, and so
        does certify.certify_open where a certificate closes).
    state : tuple, optional
        What one call carries to the next that continues the same samples (basin_state), updated
        here; None for a first call (a fresh basin_state(m), without corner_ascend). A switch is
        followed back only through its own call's samples.

    Returns
    -------
    runner_up : (S,) ndarray
        The best local maximum's |z|^2 in another basin (normalised N^2), NaN where none was found.
    switch : (S,) bool ndarray
        True where the previous sample's optimum, polished here, ends in another basin than this
        sample's optimum.
    """
    n, d, m = blocks.shape
    samples = forces.shape[0]
    runner_up = np.full(samples, np.nan)
    switch = np.zeros(samples, dtype=np.bool_)
    live = live_contacts_of(blocks)
    if state is None:
        state = basin_state(m)
    pool, fresh, previous, point, tracked, counters = state
    pool_size, before = counters[0], counters[1]     # carried maxima; samples of earlier calls
    corners = counters[2] > 0       # cold starts by corner_ascend (wrench problems)
    for k in range(samples):
        f = forces[k]
        optimum = best[k].copy()
        value = 0.0
        for p in range(m):
            value += optimum[p] ** 2
        if not exact[k] and value > 0.0:
            polished, _ = follow(blocks, f, live, optimum, ASCENT_ROUNDS)
            if polished > value:
                value = polished
                for p in range(m):
                    best[k, p] = optimum[p]
            else:
                for p in range(m):
                    optimum[p] = best[k, p]
        if value == 0.0:
            pool_size = 0
            continue
        follows = before + k > 0 and not restart[k]
        tolerance = BASIN_TOL * np.sqrt(value)
        size = remember(fresh, np.int64(0), optimum, value)   # int64, not a literal: one signature
        # the previous optimum's basin here: where its boundary point is next to this optimum, it
        # would be followed there (no switch); elsewhere following it says where it goes. Newton
        # from the previous optimum, not an ascent from its boundary point, which can slide into
        # the other basin (see docs/performance.md, Following and basins: kept)
        reached = 0.0
        tracked_kkt = False
        if follows:
            ray_point(blocks, f, previous, tracked)
            if _distance(tracked, optimum) > NEAR * np.sqrt(value):
                for p in range(m):
                    tracked[p] = previous[p]
                reached, tracked_kkt = follow(blocks, f, live, tracked, ASCENT_ROUNDS)
                if tracked_kkt:
                    size = remember(fresh, size, tracked, reached)
        # the other basins known from the previous sample, and a cold multi-start now and then
        count = 0
        starts = np.empty((pool_size + n + 2 * m, m))
        if follows:
            for j in range(pool_size):
                if _distance(pool[j], previous) > BASIN_TOL * _length(previous):
                    starts[count] = pool[j]
                    count += 1
        pooled = count
        if not follows or (before + k) % REFRESH == 0:
            cold = start_points(blocks, f, n + 2 * m)
            for j in range(cold.shape[0]):
                starts[count] = cold[j]
                count += 1
        for j in range(count):
            ray_point(blocks, f, starts[j], point)
            if corners and j >= pooled:
                found, kkt = corner_ascend(blocks, f, live, point, ASCENT_ROUNDS)
            else:
                found, kkt = ascend(blocks, f, live, point, ASCENT_ROUNDS)
            if kkt:
                size = remember(fresh, size, point, found)
        top = _length(fresh[0]) ** 2
        if top > value:         # a better local maximum than the given point (possible if uncertified)
            value = top
            for p in range(m):
                optimum[p] = fresh[0, p]
                best[k, p] = fresh[0, p]
            tolerance = BASIN_TOL * np.sqrt(value)
        # the previous basin goes on elsewhere: at a verified local maximum, or (where the ascent
        # could not verify one) at a nearly as good point far from this optimum
        away = _distance(tracked, optimum)
        switch[k] = reached > 0.0 and ((tracked_kkt and away > tolerance)
                                       or (away > JUMP * np.sqrt(value) and reached >= (1.0 - CLOSE) * value))
        for j in range(size):
            if _distance(fresh[j], optimum) > tolerance:
                other = _length(fresh[j]) ** 2
                if not other <= runner_up[k]:      # NaN until the first one
                    runner_up[k] = other
        if switch[k]:
            _follow_back(blocks, forces, best, restart, live, k, optimum, runner_up)
        pool_size = size
        for j in range(size):
            for p in range(m):
                pool[j, p] = fresh[j, p]
        for p in range(m):
            previous[p] = optimum[p]
    counters[0] = pool_size
    counters[1] = before + samples
    return runner_up, switch


@njit(cache=True, error_model="numpy")
def basin_state(m, corners=False):
    """What track_basins carries from sample to sample in an m-dimensional null space: the local
    maxima known, the previous optimum, work arrays, and counters (maxima known, samples seen,
    and 1 where the cold starts ascend by corner_ascend: corners, True for wrench problems; the
    force problems keep local.ascend, bit for bit)."""
    counters = np.zeros(3, dtype=np.int64)
    counters[2] = 1 if corners else 0
    return np.zeros((POOL, m)), np.zeros((POOL, m)), np.zeros(m), np.empty(m), np.empty(m), counters
