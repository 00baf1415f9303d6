"""The Shor-dual Newton path of relaxation.py compiled per sample with numba.

Same algorithm, same stopping rules and same results as the batched numpy version
(`relaxation.shor_bound_numpy`, kept as the readable reference and checked against this one in
the tests); this one avoids numpy's per-call overhead on tiny matrices, which dominates there
(see `make bench`). Sizes are tiny (m <= 3N - 6, N contacts), so the linear algebra is written
out: a Cholesky factorisation with a success flag doubles as the positive-definiteness test.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def _cholesky(a, out):
    """Lower Cholesky factor of a into out; False if a is not positive definite."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= out[j, k] * out[j, k]
        if not s > 0.0:
            return False
        out[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            t = a[i, j]
            for k in range(j):
                t -= out[i, k] * out[j, k]
            out[i, j] = t / out[j, j]
        for i in range(j):
            out[i, j] = 0.0
    return True


@njit(cache=True, error_model="numpy")
def _symmetric_eigen(a, vectors):
    """Eigenvalues (ascending) of the symmetric matrix a (m, m), and their unit eigenvectors as
    the columns of vectors, by cyclic Jacobi rotations. Written out rather than np.linalg.eigh,
    whose LAPACK numba loads through scipy.linalg at the first call of every process (about
    0.15 s); at these sizes Jacobi is as accurate (to a few ulps of the largest eigenvalue)."""
    m = a.shape[0]
    work = a.copy()
    for p in range(m):
        for q in range(m):
            vectors[p, q] = 1.0 if p == q else 0.0
    for _ in range(64):
        off = 0.0
        total = 0.0
        for p in range(m):
            total += work[p, p] ** 2
            for q in range(p + 1, m):
                off += work[p, q] ** 2
        if off <= 1e-32 * (total + 2.0 * off):
            break
        for p in range(m - 1):
            for q in range(p + 1, m):
                apq = work[p, q]
                if abs(apq) <= 1e-18 * (abs(work[p, p]) + abs(work[q, q])):
                    work[p, q] = 0.0   # below the rounding of the diagonal: rotating changes nothing
                    work[q, p] = 0.0
                    continue
                # the rotation angle that zeroes work[p, q]: t = tan(angle), the smaller root
                theta = (work[q, q] - work[p, p]) / (2.0 * apq)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                    if theta < 0.0:
                        t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(m):
                    kp = work[k, p]
                    kq = work[k, q]
                    work[k, p] = c * kp - s * kq
                    work[k, q] = s * kp + c * kq
                for k in range(m):
                    pk = work[p, k]
                    qk = work[q, k]
                    work[p, k] = c * pk - s * qk
                    work[q, k] = s * pk + c * qk
                # zero in exact arithmetic; the rounding left there (about eps x |a_pp|) would keep
                # near-equal eigenvalues rotating sweep after sweep
                work[p, q] = 0.0
                work[q, p] = 0.0
                for k in range(m):
                    kp = vectors[k, p]
                    kq = vectors[k, q]
                    vectors[k, p] = c * kp - s * kq
                    vectors[k, q] = s * kp + c * kq
    values = np.empty(m)
    for p in range(m):
        values[p] = work[p, p]
    # ascending, as LAPACK returns them (insertion sort: m is tiny)
    for p in range(1, m):
        k = p
        while k > 0 and values[k - 1] > values[k]:
            values[k - 1], values[k] = values[k], values[k - 1]
            for r in range(m):
                vectors[r, k - 1], vectors[r, k] = vectors[r, k], vectors[r, k - 1]
            k -= 1
    return values


@njit(cache=True, error_model="numpy")
def _matmul(a, b, out):
    """out = a b for square matrices of one size (out must be neither)."""
    m = a.shape[0]
    for p in range(m):
        for q in range(m):
            total = 0.0
            for r in range(m):
                total += a[p, r] * b[r, q]
            out[p, q] = total


@njit(cache=True, error_model="numpy")
def _forward(low, rhs, out):
    """out = L^{-1} rhs for a lower triangular L."""
    n = low.shape[0]
    for i in range(n):
        s = rhs[i]
        for k in range(i):
            s -= low[i, k] * out[k]
        out[i] = s / low[i, i]


@njit(cache=True, error_model="numpy")
def _cho_solve(low, b, out):
    """Solve (L L^T) x = b for one right-hand side."""
    n = low.shape[0]
    _forward(low, b, out)
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= low[k, i] * out[k]
        out[i] = s / low[i, i]


@njit(cache=True, error_model="numpy")
def _psd_factor(a, out):
    """Columns F with a = F F^T for a positive semidefinite a (pivoted Cholesky, pivots below
    1e-12 of the largest diagonal dropped); returns the rank, the number of columns filled."""
    n = a.shape[0]
    work = a.copy()
    top = 0.0
    for p in range(n):
        top = max(top, work[p, p])
    rank = 0
    for _ in range(n):
        pivot = 0
        for p in range(1, n):
            if work[p, p] > work[pivot, pivot]:
                pivot = p
        if not work[pivot, pivot] > 1e-12 * top:
            break
        root = np.sqrt(work[pivot, pivot])
        for p in range(n):
            out[p, rank] = work[p, pivot] / root
        for p in range(n):
            for q in range(n):
                work[p, q] -= out[p, rank] * out[q, rank]
        rank += 1
    return rank


@njit(cache=True, error_model="numpy")
def _dual(gram, lin, const, live, mu, shifted, low, b, y):
    """Fill M - I, its factor, b and y = (M - I)^{-1} b / 2; return (ok, phi) with
    phi = b . y / 2 - sum mu_k e_k (e_k: the constant terms of the constraints)."""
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
    if not _cholesky(shifted, low):
        return False, np.inf
    _cho_solve(low, b, y)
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
def _barrier(mu, live, tau, cones):
    """tau (sum of log mu_k over the plain multipliers + sum of log(lam^2 - |w|^2) over the cones);
    -inf outside the cone of feasible multipliers (cones: see _solve_sample)."""
    s = 0.0
    for i in range(mu.shape[0]):
        if not live[i]:
            continue
        if cones[i] < 0:
            if not mu[i] > 0.0:
                return -np.inf
            s += np.log(mu[i])
        elif cones[i] == i:
            slack = _cone_slack(mu, cones, i)
            if not (mu[i] > 0.0 and slack > 0.0):
                return -np.inf
            s += np.log(slack)
    return tau * s


@njit(cache=True, error_model="numpy")
def _cone_slack(mu, cones, head):
    """lam^2 - |w|^2 of the cone whose multiplier lam is mu[head] (its w: the entries that follow)."""
    slack = mu[head] ** 2
    k = head + 1
    while k < cones.shape[0] and cones[k] == head:
        slack -= mu[k] ** 2
        k += 1
    return slack


@njit(cache=True, error_model="numpy")
def _constraints(gram, lin, const, live, y, g, v):
    """g_k(y) = y^T G_k y - c_k . y + e_k and v_k = 2 G_k y - c_k for every constraint."""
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
def _dual_hessian(low, v, w, hess, mask):
    """hess = 1/2 V (M - I)^{-1} V^T over the masked constraints (identity elsewhere), as
    1/2 W W^T with rows w_k = L^{-1} v_k (w is filled); low is the Cholesky factor L of M - I."""
    n, m = v.shape
    for i in range(n):
        if mask[i]:
            _forward(low, v[i], w[i])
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
def _polish(gram, lin, const, live, mu, y, active, work_mm, work_m, work_nm, work_nn, work_n, steps):
    """Newton on g_i(y(mu)) = 0 over the active contacts with the others' multipliers at 0.

    Near the end of the path the active set is known; without the barrier Newton converges
    quadratically. Accepted only if it lands on an exact KKT point: multipliers > 0, M - I
    positive definite, active constraints at 0 and the rest satisfied. Then phi = |y|^2 and the
    bound is met exactly. mu and y are changed only when accepted; returns (accepted, iterations).
    """
    n, m = lin.shape
    shifted, low = work_mm[0], work_mm[1]
    b = work_m[0]
    v, w = work_nm[0], work_nm[1]
    hess, hlow = work_nn[0], work_nn[1]
    g, step, trial = work_n[0], work_n[1], work_n[2]
    ytrial = np.empty(m)
    for i in range(n):
        trial[i] = mu[i] if active[i] else 0.0
    for it in range(steps):
        ok, phi = _dual(gram, lin, const, live, trial, shifted, low, b, ytrial)
        if not ok:
            return False, it
        _constraints(gram, lin, const, live, ytrial, g, v)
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
        _dual_hessian(low, v, w, hess, active)
        for i in range(n):
            g[i] = g[i] if active[i] else 0.0
        if not _cholesky(hess, hlow):
            return False, it
        _cho_solve(hlow, g, step)   # grad = -g, so the Newton step is +H^{-1} g
        for i in range(n):
            trial[i] += step[i]
            if active[i] and not trial[i] > 0.0:
                return False, it
    return False, steps


@njit(cache=True, error_model="numpy")
def _solve_square(a, b):
    """Gaussian elimination with partial pivoting, in place (b becomes the solution); False if a
    is singular to working precision."""
    n = a.shape[0]
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(a[i, j]))
    for c in range(n):
        pivot = c
        for r in range(c + 1, n):
            if abs(a[r, c]) > abs(a[pivot, c]):
                pivot = r
        if not abs(a[pivot, c]) > 1e-14 * scale:
            return False
        if pivot != c:
            for j in range(n):
                a[c, j], a[pivot, j] = a[pivot, j], a[c, j]
            b[c], b[pivot] = b[pivot], b[c]
        for r in range(c + 1, n):
            factor = a[r, c] / a[c, c]
            for j in range(c, n):
                a[r, j] -= factor * a[c, j]
            b[r] -= factor * b[c]
    for c in range(n - 1, -1, -1):
        s = b[c]
        for j in range(c + 1, n):
            s -= a[c, j] * b[j]
        b[c] = s / a[c, c]
    return True


@njit(cache=True, error_model="numpy")
def _snap_to_corner(gram, lin, const, live, y, steps=6):
    """Where as many constraints are (nearly) active as z has dimensions, Newton on g_A(z) = 0.

    At such a corner a constraint can be active with a zero multiplier, and then the objective
    pins y down only to the square root of its accuracy; the corner itself is an isolated root
    of a square system, found to machine precision in a few steps. y is replaced only by a
    feasible corner next to it (y itself may be infeasible by rounding where the path stopped).
    """
    n, m = lin.shape
    g = np.empty(n)
    v = np.empty((n, m))
    _constraints(gram, lin, const, live, y, g, v)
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
    for _ in range(steps):
        _constraints(gram, lin, const, live, z, g, v)
        for a in range(m):
            rhs[a] = -g[rows[a]]
            for p in range(m):
                jac[a, p] = v[rows[a], p]
        if not _solve_square(jac, rhs):
            return
        dz = rhs
        size = 0.0
        for p in range(m):
            z[p] += dz[p]
            size += dz[p] * dz[p]
        if size <= 1e-30:
            break
    _constraints(gram, lin, const, live, z, g, v)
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
def _logdet(low):
    """log det of L L^T."""
    s = 0.0
    for p in range(low.shape[0]):
        s += np.log(low[p, p])
    return 2.0 * s


@njit(cache=True, error_model="numpy")
def _cone_terms(mu, live, cones, tau, grad, hess):
    """Add the gradient and Hessian of -tau log(lam^2 - |w|^2) of every cone (see _solve_sample)."""
    n = mu.shape[0]
    for h in range(n):
        if not (live[h] and cones[h] == h):
            continue
        slack = _cone_slack(mu, cones, h)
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
def _solve_sample(gram, factors, signs, ranks, lin, const, live, max_iter, path_gap, floor, tau_factor, tau_start,
                  polish_below, logdet, mu, y, work_mm, work_m, work_nm, work_nn, work_n, cones, prune_below=-np.inf,
                  warm=False, split_above=np.inf, split_tau=0.0):
    """Newton path for one sample; mu and y are filled in place; returns (phi, iterations).

    G_k = sum_r signs[k, r] F_k[:, r] F_k[:, r]^T with F_k = factors[k][:, :ranks[k]]: the log det
    terms then cost O(rank^2 m) per pair of constraints. A constraint whose G_k is indefinite (a
    product of two linear bounds) has signs of both kinds; M - I must still start positive definite.
    work_*: scratch arrays allocated once per batch: (2, m, m), (3, m), (2, n, m), (2, n, n), (3, n).
    On return work_mm[1] holds the Cholesky factor of M - I at the final mu (when phi is finite).
    prune_below: stop as soon as phi, a valid bound at every iterate, is at or below this value.
    warm: start from the given mu (M - I must be positive definite there) instead of mu = 2.
    split_above, split_tau: stop once back on the path at a barrier weight <= split_tau where even
    the dual optimum, at least phi less twice the barrier's gap, is above split_above.
    cones (n,): -1 for a constraint with its own multiplier mu_k >= 0; constraints k = h, h + 1,
    ..., h + c with cones[k] = h share one second-order cone, mu_h >= |(mu_h+1, ..., mu_h+c)|
    (their sum is >= 0 on the feasible set only inside it), with the barrier -tau log of
    mu_h^2 - |w|^2. The path then starts inside the cone (warm) and is not polished.
    """
    n, m = lin.shape
    shifted, low = work_mm[0], work_mm[1]
    b, ytrial = work_m[0], work_m[2]
    v, w = work_nm[0], work_nm[1]
    hess, hlow = work_nn[0], work_nn[1]
    grad, step, trial = work_n[0], work_n[1], work_n[2]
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
    fresh = False                        # shifted, low, b and ytrial hold the accepted trial's dual
    phi = np.inf
    for _ in range(max_iter):
        if fresh:
            ok = True
            for p in range(m):
                y[p] = ytrial[p]
        else:
            ok, phi = _dual(gram, lin, const, live, mu, shifted, low, b, y)
        if not ok or phi <= prune_below:
            break
        _constraints(gram, lin, const, live, y, grad, v)
        if logdet:
            for i in range(n):
                for r in range(ranks[i]):
                    _forward(low, factors[i, :, r], reduced[i, r])
        _dual_hessian(low, v, w, hess, live)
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
        _cone_terms(mu, live, cones, tau, grad, hess)
        if not _cholesky(hess, hlow):
            break
        _cho_solve(hlow, grad, step)
        decrement = 0.0
        alpha = 1.0
        for i in range(n):
            step[i] = -step[i]
            decrement -= grad[i] * step[i]
            if live[i] and cones[i] < 0 and step[i] < 0.0:
                alpha = min(alpha, -0.99 * mu[i] / step[i])
        value = phi - _barrier(mu, live, tau, cones) - weight * tau * _logdet(low)
        accepted = False
        phi_next = phi
        for _h in range(40):
            for i in range(n):
                trial[i] = mu[i] + alpha * step[i]
            ok_t, phi_t = _dual(gram, lin, const, live, trial, shifted, low, b, ytrial)
            if ok_t and (phi_t - _barrier(trial, live, tau, cones) - weight * tau * _logdet(low)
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
            accepted, spent = _polish(gram, lin, const, live, mu, y, active, work_mm, work_m, work_nm,
                                      work_nn, work_n, 6)
            fresh = False                # the polish used the scratch arrays
            iterations += spent
            if accepted:
                break
    ok, phi = _dual(gram, lin, const, live, mu, shifted, low, b, y)
    if ok:
        _snap_to_corner(gram, lin, const, live, y)
    return phi if ok else np.inf, iterations


# nogil: the chunks of one log may run in threads at once (pipeline.py)
@njit(cache=True, error_model="numpy", nogil=True)
def shor_path(gram, lin, const, live, max_iter, path_gap, floor, tau_factor, tau_start, polish_below,
              logdet, follows, lite_steps, full_every, tight_gap):
    """Run the Newton path for every sample: constraints k = 1..K of the form
    z^T G_k z - c_k . z + e_k <= 0 with gram (K, m, m), lin (S, K, m), const (S, K), live (K,).

    follows (S,): True where a sample continues the previous one's trial. Such a sample after one
    where the path did not end tight (phi and |y|^2 further apart than tight_gap, relative) gets
    lite_steps only, except every full_every-th in a row, which gets max_iter: a return to a
    tight relaxation is then noticed.
    Returns phi (S,), y (S, m), mu (S, N), iterations (S,).
    """
    s, n, m = lin.shape
    phi = np.empty(s)
    ys = np.zeros((s, m))
    mus = np.zeros((s, n))
    iterations = np.zeros(s, dtype=np.int64)
    work_mm = np.empty((2, m, m))
    work_m = np.empty((3, m))
    work_nm = np.empty((2, n, m))
    work_nn = np.empty((2, n, n))
    work_n = np.empty((3, n))
    plain = np.full(n, -1, dtype=np.int64)   # no cones (see _solve_sample)
    # G_k = F_k F_k^T, the same for every sample
    factors = np.zeros((n, m, m))
    signs = np.ones((n, m))
    ranks = np.zeros(n, dtype=np.int64)
    if logdet:
        for i in range(n):
            if live[i]:
                ranks[i] = _psd_factor(gram[i], factors[i])
    lite_run = 0
    for k in range(s):
        steps = max_iter
        if follows[k] and k > 0 and lite_run < full_every:
            size = 0.0
            for p in range(m):
                size += ys[k - 1, p] ** 2
            if not abs(phi[k - 1] - size) <= tight_gap * max(phi[k - 1], floor):
                steps = lite_steps
        lite_run = lite_run + 1 if steps < max_iter else 0
        phi[k], iterations[k] = _solve_sample(gram, factors, signs, ranks, lin[k], const[k], live, steps, path_gap,
                                              floor, tau_factor, tau_start, polish_below, logdet, mus[k], ys[k],
                                              work_mm, work_m, work_nm, work_nn, work_n, plain)
    return phi, ys, mus, iterations


def warm_up() -> None:
    """Compile (or load from the cache) the kernel now, so that no timing includes it. The call
    has the argument types of relaxation.shor_bound (which always passes logdet): numba compiles
    and caches one specialisation per pattern of types, and loads each one at every start of a
    process."""
    shor_path(np.eye(1)[None].copy(), np.ones((1, 1, 1)), np.zeros((1, 1)), np.ones(1, dtype=np.bool_), 2, 1e-10,
              1e-12, 0.01, 0.1, 0.05, True, np.zeros(1, dtype=np.bool_), 2, 16, 1e-6)
