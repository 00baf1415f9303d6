"""The Shor dual's barrier path for one sample, and the root relaxation of a batch (shor_path).

The same algorithm, stopping rules and results as the batched numpy reference
(relaxation.shor_bound_numpy); compiled per sample, it avoids numpy's per-call overhead on tiny
matrices. Nodes and certificates (store.py) run the same path with their own constraints.
The math: docs/design.md, sections 6.4 and 6.5.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from .linalg import cho_solve, cholesky, forward_solve, log_det, psd_factor, solve_square

#: the K constraints g_k(z) = z^T G_k z - c_k . z + e_k <= 0 of one dual: gram (K, m, m) G_k; factor
#: (K, m, R), sign (K, R), rank (K,) G_k = sum_r sign[k, r] factor[k, :, r] factor[k, :, r]^T over
#: r < rank[k]; lin (K, m) c_k; const (K,) e_k; live (K,) bool; cones (K,) int (see solve_sample)
Dual = namedtuple("Dual", ["gram", "factor", "sign", "rank", "lin", "const", "live", "cones"])
#: the settings of one barrier path (see solve_sample)
Path = namedtuple("Path", ["steps", "path_gap", "floor", "tau_factor", "tau_start", "polish_below", "logdet",
                           "prune_below", "warm", "split_above", "split_tau"])
#: scratch arrays of one path, allocated once per batch (workspace): mm (2, m, m), mv (3, m),
#: nm (2, K, m), nn (2, K, K), nv (3, K)
Work = namedtuple("Work", ["mm", "mv", "nm", "nn", "nv"])
#: Newton steps of the corner snap at most (it converges quadratically)
SNAP_STEPS = 6
#: Newton steps of the dual polish at most
POLISH_STEPS = 6


@njit(cache=True, error_model="numpy")
def workspace(count, m):
    """Scratch arrays for paths of count constraints in m dimensions (Work)."""
    return Work(np.empty((2, m, m)), np.empty((3, m)), np.empty((2, count, m)), np.empty((2, count, count)),
                np.empty((3, count)))


@njit(cache=True, error_model="numpy")
def dual_point(dual, mu, shifted, low, b, y):
    """The dual function at the multipliers mu (K,) of the constraints dual (Dual).

    Fills shifted (m, m) = M - I, low (m, m) its Cholesky factor, b (m,) = sum mu_k c_k and
    y (m,) = (M - I)^{-1} b / 2, the Lagrangian's maximiser.

    Returns
    -------
    ok : bool
        Whether M - I is positive definite (else phi is inf).
    phi : float
        b . y / 2 - sum mu_k e_k, an upper bound on |z|^2 over the feasible set where ok.
    """
    gram, lin, const, live = dual.gram, dual.lin, dual.const, dual.live
    n, m = lin.shape
    for p in range(m):
        b[p] = 0.0
        for q in range(m):
            shifted[p, q] = -1.0 if p == q else 0.0
    for i in range(n):
        if live[i]:
            for p in range(m):
                b[p] += mu[i] * lin[i, p]
                for q in range(m):
                    shifted[p, q] += mu[i] * gram[i, p, q]
    if not cholesky(shifted, low):
        return False, np.inf
    cho_solve(low, b, y)
    phi = 0.0
    for p in range(m):
        y[p] *= 0.5
        phi += b[p] * y[p]
    shift = 0.0
    for i in range(n):
        if live[i]:
            shift += mu[i] * const[i]
    return True, 0.5 * phi - shift


@njit(cache=True, error_model="numpy")
def barrier(mu, live, tau, cones):
    """tau (sum of log mu_k over the plain multipliers + sum of log(lam^2 - |w|^2) over the cones);
    -inf outside the cone of feasible multipliers (cones: see solve_sample)."""
    s = 0.0
    for i in range(mu.shape[0]):
        if not live[i]:
            continue
        if cones[i] < 0:
            if not mu[i] > 0.0:
                return -np.inf
            s += np.log(mu[i])
        elif cones[i] == i:
            slack = cone_slack(mu, cones, i)
            if not (mu[i] > 0.0 and slack > 0.0):
                return -np.inf
            s += np.log(slack)
    return tau * s


@njit(cache=True, error_model="numpy")
def cone_slack(mu, cones, head):
    """lam^2 - |w|^2 of the cone whose multiplier lam is mu[head] (its w: the entries that follow)."""
    slack = mu[head] ** 2
    k = head + 1
    while k < cones.shape[0] and cones[k] == head:
        slack -= mu[k] ** 2
        k += 1
    return slack


@njit(cache=True, error_model="numpy")
def constraint_terms(dual, y, g, v):
    """Every constraint's value g (K,) g_k(y) = y^T G_k y - c_k . y + e_k (0 where not live) and
    gradient v (K, m) v_k = 2 G_k y - c_k at y (m,), for the constraints dual (Dual)."""
    gram, lin, const, live = dual.gram, dual.lin, dual.const, dual.live
    n, m = lin.shape
    for i in range(n):
        gi = 0.0
        for p in range(m):
            gy = 0.0
            for q in range(m):
                gy += gram[i, p, q] * y[q]
            gi += y[p] * gy - lin[i, p] * y[p]
            v[i, p] = 2.0 * gy - lin[i, p]
        g[i] = gi + const[i] if live[i] else 0.0


@njit(cache=True, error_model="numpy")
def dual_hessian(low, v, w, hess, mask):
    """hess = 1/2 V (M - I)^{-1} V^T over the masked constraints (identity elsewhere), as
    1/2 W W^T with rows w_k = L^{-1} v_k (w is filled); low is the Cholesky factor L of M - I."""
    n, m = v.shape
    for i in range(n):
        if mask[i]:
            forward_solve(low, v[i], w[i])
    for i in range(n):
        for j in range(i + 1):
            if mask[i] and mask[j]:
                h = 0.0
                for p in range(m):
                    h += w[i, p] * w[j, p]
                hess[i, j] = 0.5 * h
            else:
                hess[i, j] = 1.0 if i == j else 0.0
            hess[j, i] = hess[i, j]


@njit(cache=True, error_model="numpy")
def polish_dual(dual, mu, y, active, work):
    """Newton on g_i(y(mu)) = 0 over the active contacts with the others' multipliers at 0.

    Near the end of the path the active set is known; without the barrier Newton converges
    quadratically. Accepted only if it lands on an exact KKT point: multipliers > 0, M - I positive
    definite, active constraints at 0 and the rest satisfied. Then phi = |y|^2 and the bound is met
    exactly.

    Parameters
    ----------
    dual : Dual
        The constraints.
    mu : (K,) ndarray
        The multipliers; replaced only where accepted.
    y : (m,) ndarray
        The maximiser; replaced only where accepted.
    active : (K,) bool ndarray
        The active set.
    work : Work
        The path's scratch arrays.

    Returns
    -------
    accepted : bool
    iterations : int
    """
    n, m = dual.lin.shape
    shifted, low = work.mm[0], work.mm[1]
    b = work.mv[0]
    v, w = work.nm[0], work.nm[1]
    hess, hlow = work.nn[0], work.nn[1]
    g, step, trial = work.nv[0], work.nv[1], work.nv[2]
    steps = POLISH_STEPS
    ytrial = np.empty(m)
    for i in range(n):
        trial[i] = mu[i] if active[i] else 0.0
    for it in range(steps):
        ok, phi = dual_point(dual, trial, shifted, low, b, ytrial)
        if not ok:
            return False, it
        constraint_terms(dual, ytrial, g, v)
        worst = 0.0
        for i in range(n):
            if active[i]:
                worst = max(worst, abs(g[i]))
            elif g[i] > 1e-13:
                return False, it
        if worst <= 1e-14:
            for i in range(n):
                mu[i] = trial[i]
            for p in range(m):
                y[p] = ytrial[p]
            return True, it
        dual_hessian(low, v, w, hess, active)
        for i in range(n):
            g[i] = g[i] if active[i] else 0.0
        if not cholesky(hess, hlow):
            return False, it
        cho_solve(hlow, g, step)   # grad = -g, so the Newton step is +H^{-1} g
        for i in range(n):
            trial[i] += step[i]
            if active[i] and not trial[i] > 0.0:
                return False, it
    return False, steps


@njit(cache=True, error_model="numpy")
def snap_to_corner(dual, y):
    """Where as many constraints are (nearly) active as z has dimensions, Newton on g_A(z) = 0.

    At such a corner a constraint can be active with a zero multiplier, and then the objective
    pins y down only to the square root of its accuracy; the corner itself is an isolated root
    of a square system, found to machine precision in a few steps. y is replaced only by a
    feasible corner next to it (y itself may be infeasible by rounding where the path stopped).
    dual: the constraints (Dual); y (m,) is changed in place.
    """
    live = dual.live
    n, m = dual.lin.shape
    g = np.empty(n)
    v = np.empty((n, m))
    constraint_terms(dual, y, g, v)
    rows = np.empty(m, dtype=np.int64)
    count = 0
    for i in range(n):
        if live[i] and abs(g[i]) <= 1e-7:
            if count == m:
                return
            rows[count] = i
            count += 1
    if count != m:
        return
    z = y.copy()
    jac = np.empty((m, m))
    rhs = np.empty(m)
    for _ in range(SNAP_STEPS):
        constraint_terms(dual, z, g, v)
        for a in range(m):
            rhs[a] = -g[rows[a]]
            for p in range(m):
                jac[a, p] = v[rows[a], p]
        if not solve_square(jac, rhs):
            return
        dz = rhs
        size = 0.0
        for p in range(m):
            z[p] += dz[p]
            size += dz[p] * dz[p]
        if size <= 1e-30:
            break
    constraint_terms(dual, z, g, v)
    length = 0.0
    moved = 0.0
    for p in range(m):
        length += y[p] * y[p]
        moved += (z[p] - y[p]) ** 2
    for i in range(n):
        if live[i] and not g[i] <= 1e-14:
            return
    if moved <= 1e-10 * length:
        for p in range(m):
            y[p] = z[p]


@njit(cache=True, error_model="numpy")
def cone_terms(mu, live, cones, tau, grad, hess):
    """Add the gradient and Hessian of -tau log(lam^2 - |w|^2) of every cone (see solve_sample)."""
    n = mu.shape[0]
    for h in range(n):
        if not (live[h] and cones[h] == h):
            continue
        slack = cone_slack(mu, cones, h)
        end = h + 1
        while end < n and cones[end] == h:
            end += 1
        # d/dx of -log(x^T J x), J = diag(1, -1, ..., -1): -2 J x / s; Hessian -2 J / s + 4 J x x^T J / s^2
        for a in range(h, end):
            ja = 1.0 if a == h else -1.0
            grad[a] -= tau * 2.0 * ja * mu[a] / slack
            for b in range(h, end):
                jb = 1.0 if b == h else -1.0
                term = 4.0 * ja * mu[a] * jb * mu[b] / slack ** 2
                if a == b:
                    term -= 2.0 * ja / slack
                hess[a, b] += tau * term


@njit(cache=True, error_model="numpy")
def solve_sample(dual, path, mu, y, work):
    """The barrier path of the Shor dual for one sample's constraints.

    Parameters
    ----------
    dual : Dual
        The K constraints. G_k by its signed rank factors makes the log det terms cost
        O(rank^2 m) per pair of constraints; an indefinite G_k (a product of two linear bounds)
        has signs of both kinds (M - I must still start positive definite). cones (K,): -1 for a
        constraint with its own multiplier mu_k >= 0; constraints k = h, h + 1, ..., h + c with
        cones[k] = h share one second-order cone mu_h >= |(mu_h+1, ..., mu_h+c)|, with the
        barrier -tau log(mu_h^2 - |w|^2) (the path then starts inside the cone, warm).
    path : Path
        steps: Newton steps at most; path_gap, floor: the path ends once the barrier's gap is
        below path_gap max(phi, floor); tau_start, tau_factor: the barrier weight's start and its
        factor at each return to the central path; polish_below: the weight below which the dual
        polish is tried (0: never); logdet: with the -tau log det(M - I) term; prune_below: stop
        once phi, a valid bound at every iterate, is at or below it; warm: start from the given
        mu instead of mu = 2; split_above, split_tau: stop once back on the path at a weight
        <= split_tau where phi less twice the barrier's gap is still above split_above.
    mu : (K,) ndarray
        The multipliers, filled in place (read first where warm).
    y : (m,) ndarray
        Filled with the Lagrangian's maximiser at the final mu.
    work : Work
        Scratch arrays; on return work.mm[1] holds the Cholesky factor of M - I at the final mu.

    Returns
    -------
    phi : float
        The bound at the final mu (normalised, like |z|^2); inf where M - I is not positive definite.
    iterations : int
        Newton steps taken (the polish's included).
    """
    gram, factors, signs, ranks, lin, const, live, cones = dual
    max_iter, path_gap, floor, tau_factor, tau_start, polish_below, logdet, prune_below, warm, split_above, \
        split_tau = path
    n, m = lin.shape
    shifted, low = work.mm[0], work.mm[1]
    b, ytrial = work.mv[0], work.mv[2]
    v, w = work.nm[0], work.nm[1]
    hess, hlow = work.nn[0], work.nn[1]
    grad, step, trial = work.nv[0], work.nv[1], work.nv[2]
    active = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        if not live[i]:
            mu[i] = 0.0
        elif not warm:
            mu[i] = 2.0
    # barrier parameter count: one per plain multiplier, two per cone, plus m for the log det term
    count = m if logdet else 0
    for i in range(n):
        if cones[i] < 0:
            count += 1
        elif cones[i] == i:
            count += 2
    tau = tau_start
    iterations = 0
    weight = 1.0 if logdet else 0.0      # the -tau log det(M - I) barrier term, on or off
    reduced = np.empty((n, factors.shape[2], m))        # rows r: L^{-1} F_k[:, r]
    column = np.empty(m)   # F_k[:, r] contiguous: forward_solve is compiled for contiguous vectors only
    fresh = False                        # shifted, low, b and ytrial hold the accepted trial's dual
    phi = np.inf
    for _ in range(max_iter):
        if fresh:
            ok = True
            for p in range(m):
                y[p] = ytrial[p]
        else:
            ok, phi = dual_point(dual, mu, shifted, low, b, y)
        if not ok or phi <= prune_below:
            break
        constraint_terms(dual, y, grad, v)
        if logdet:
            for i in range(n):
                for r in range(ranks[i]):
                    column[:] = factors[i, :, r]
                    forward_solve(low, column, reduced[i, r])
        dual_hessian(low, v, w, hess, live)
        for i in range(n):
            if not live[i]:
                grad[i] = 0.0
                continue
            # tr((M - I)^{-1} G_i) and tr((M - I)^{-1} G_i (M - I)^{-1} G_j) from the factors
            trace = 0.0
            for r in range(ranks[i]):
                for p in range(m):
                    trace += signs[i, r] * reduced[i, r, p] ** 2
            grad[i] = -grad[i] - weight * tau * trace
            if cones[i] < 0:
                grad[i] -= tau / mu[i]
                hess[i, i] += tau / mu[i] ** 2
            if logdet:
                for j in range(i + 1):      # symmetric: the pair (j, i) gets the same term
                    if live[j]:
                        curvature = 0.0
                        for r in range(ranks[i]):
                            for t in range(ranks[j]):
                                dot = 0.0
                                for p in range(m):
                                    dot += reduced[i, r, p] * reduced[j, t, p]
                                curvature += signs[i, r] * signs[j, t] * dot * dot
                        hess[i, j] += tau * curvature
                        if j != i:
                            hess[j, i] += tau * curvature
        cone_terms(mu, live, cones, tau, grad, hess)
        if not cholesky(hess, hlow):
            break
        cho_solve(hlow, grad, step)
        decrement = 0.0
        alpha = 1.0
        for i in range(n):
            step[i] = -step[i]
            decrement -= grad[i] * step[i]
            if live[i] and cones[i] < 0 and step[i] < 0.0:
                alpha = min(alpha, -0.99 * mu[i] / step[i])
        value = phi - barrier(mu, live, tau, cones) - weight * tau * log_det(low)
        accepted = False
        phi_next = phi
        for _h in range(40):
            for i in range(n):
                trial[i] = mu[i] + alpha * step[i]
            ok_t, phi_t = dual_point(dual, trial, shifted, low, b, ytrial)
            if ok_t and (phi_t - barrier(trial, live, tau, cones) - weight * tau * log_det(low)
                         <= value - 1e-4 * alpha * decrement + 1e-15 * abs(value)):
                accepted = True
                break
            alpha *= 0.5
        if accepted:
            for i in range(n):
                mu[i] = trial[i]
            phi_next = phi_t
        else:
            alpha = 0.0
        iterations += 1
        centred = alpha == 1.0 and decrement <= count * tau
        tau_old = tau
        if centred:
            tau *= tau_factor
        if (centred and count * tau_old < path_gap * max(phi, floor)) or alpha == 0.0:
            break
        fresh, phi = True, phi_next
        if centred and tau_old <= split_tau and phi - 2.0 * count * tau_old > split_above:
            break
        if centred and tau_old < polish_below:
            # active: multipliers well above the barrier's scale (mu_i s_i = tau on the path)
            for i in range(n):
                active[i] = live[i] and mu[i] > np.sqrt(tau_old)
            accepted, spent = polish_dual(dual, mu, y, active, work)
            fresh = False                # the polish used the scratch arrays
            iterations += spent
            if accepted:
                break
    ok, phi = dual_point(dual, mu, shifted, low, b, y)
    if ok:
        snap_to_corner(dual, y)
    return phi if ok else np.inf, iterations


# nogil: the chunks of one log may run in threads at once (pipeline.py)
@njit(cache=True, error_model="numpy", nogil=True)
def shor_path(gram, lin, const, live, max_iter, path_gap, floor, tau_factor, tau_start, polish_below,
              logdet, follows, lite_steps, full_every, tight_gap, warm, memory=None):
    """The root relaxation of a batch: the Shor dual's barrier path for every sample.

    Parameters
    ----------
    gram : (K, m, m) ndarray
        G_k of the K constraints z^T G_k z - c_k . z + e_k <= 0, the same for every sample.
    lin : (S, K, m) ndarray
        c_k per sample.
    const : (S, K) ndarray
        e_k per sample.
    live : (K,) bool ndarray
        The constraints that count.
    max_iter, path_gap, floor, tau_factor, tau_start, polish_below, logdet
        The path's settings (Path; settings.py holds the engine's).
    follows : (S,) bool ndarray
        True where a sample continues the previous one's trial. Such a sample after one where the
        path did not end tight (phi and |y|^2 further apart than tight_gap, relative) gets
        lite_steps only, except every full_every-th in a row, which gets max_iter: a return to a
        tight relaxation is then noticed.
    lite_steps, full_every : int
    tight_gap : float
    warm : bool
        Whether a sample that continues a tight one first tries the dual polish from that one's
        multipliers and active set (polish_dual; accepted only at an exact KKT point, so its bound
        holds as the path's does), before a path of its own (see docs/performance.md, Wrench
        contacts). The engine sets it for wrench problems; the force problems keep their path.
    memory : (2,) or (2 + K,) ndarray, optional
        What the path carries from the last sample of one call to the first of the next that
        continues it (whether it ended loose, the run of lite samples, and where it has room, that
        sample's multipliers, from which a warm first sample polishes), updated here; None for a
        first call.

    Returns
    -------
    phi : (S,) ndarray
        The bounds on |z|^2 (normalised).
    y : (S, m) ndarray
        The Lagrangian's maximisers.
    mu : (S, K) ndarray
        The multipliers.
    iterations : (S,) int ndarray
        Newton steps per sample.
    """
    s, n, m = lin.shape
    phi = np.empty(s)
    ys = np.zeros((s, m))
    mus = np.zeros((s, n))
    iterations = np.zeros(s, dtype=np.int64)
    work = workspace(n, m)
    plain = np.full(n, -1, dtype=np.int64)   # no cones (see solve_sample)
    # G_k = F_k F_k^T, the same for every sample
    factors = np.zeros((n, m, m))
    signs = np.ones((n, m))
    ranks = np.zeros(n, dtype=np.int64)
    if logdet:
        for i in range(n):
            if live[i]:
                ranks[i] = psd_factor(gram[i], factors[i])
    if memory is None:
        memory = np.zeros(2)
    loose = memory[0] > 0.0     # the previous sample's path did not end tight
    lite_run = int(memory[1])
    carried = memory.shape[0] == 2 + n      # with the previous sample's multipliers
    active = np.zeros(n, dtype=np.bool_)
    for k in range(s):
        steps = max_iter
        if follows[k] and loose and lite_run < full_every:
            steps = lite_steps
        lite_run = lite_run + 1 if steps < max_iter else 0
        # the same types as a node's dual (store.node_bound): one compiled path serves both
        dual = Dual(gram[:n], factors[:n], signs[:n], ranks[:n], lin[k], const[k], live[:n], plain[:n])
        polished = False
        if warm and follows[k] and not loose and (k > 0 or carried):
            for i in range(n):
                mus[k, i] = mus[k - 1, i] if k > 0 else memory[2 + i]
                active[i] = live[i] and mus[k, i] > 0.0
            polished, iterations[k] = polish_dual(dual, mus[k], ys[k], active, work)
            if polished:
                _, phi[k] = dual_point(dual, mus[k], work.mm[0], work.mm[1], work.mv[0], ys[k])
                snap_to_corner(dual, ys[k])
        if not polished:
            path = Path(steps, path_gap, floor, tau_factor, tau_start, polish_below, logdet, -np.inf, False, np.inf,
                        0.0)
            phi[k], spent = solve_sample(dual, path, mus[k], ys[k], work)
            iterations[k] += spent
        size = 0.0
        for p in range(m):
            size += ys[k, p] ** 2
        loose = not abs(phi[k] - size) <= tight_gap * max(phi[k], floor)
    if s > 0:
        memory[0] = 1.0 if loose else 0.0
        memory[1] = lite_run
        if memory.shape[0] == 2 + n:
            for i in range(n):
                memory[2 + i] = mus[s - 1, i]
    return phi, ys, mus, iterations
