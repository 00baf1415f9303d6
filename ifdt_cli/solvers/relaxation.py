"""Shor relaxation of IFDT: a proven upper bound and a candidate, for many samples at once.

In null-space coordinates (problem.py) IFDT maximises |z|^2 subject to g_i(z) = z^T G_i z -
c_i . z <= 0. For multipliers mu >= 0 with M(mu) = sum mu_i G_i larger than the identity, the
Lagrangian's supremum phi(mu) = b^T (M - I)^{-1} b / 4 (b = sum mu_i c_i) bounds the optimum; a
barrier Newton path minimises it. Where the relaxation is tight the bound and the candidate meet
(a certified optimum); elsewhere the certification (kernels/certify.py) closes the gap. The math:
docs/design.md, section 6.4. shor_bound runs the compiled path (kernels/shor.py);
shor_bound_numpy is the same path batched in numpy, the readable reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .compiled import kernel
from .kernels.settings import (FLOOR, FULL_EVERY, LITE_STEPS, LIVE, MAX_ITER, PATH_GAP, POLISH_BELOW, ROOT_STEPS,
                               TAU_FACTOR, TAU_START)
from .problem import CERTIFIED_GAP, ray_to_boundary


@dataclass(frozen=True)
class RelaxationResult:
    """Per sample, in normalised units: upper_bound (S,) >= the optimum of |z|^2; candidate (S, m)
    a feasible point on the boundary; maximiser (S, m) the Lagrangian's maximiser y, which is
    feasible where the relaxation is tight but may not be elsewhere; multipliers (S, N);
    iterations (S,) Newton steps."""

    upper_bound: np.ndarray
    candidate: np.ndarray
    maximiser: np.ndarray
    multipliers: np.ndarray
    iterations: np.ndarray


def shor_bound(blocks: np.ndarray, forces: np.ndarray, *, polish: bool = True, logdet: bool = True,
               max_iter: int = ROOT_STEPS, follows: np.ndarray | None = None,
               memory: np.ndarray | None = None, warm: bool = False,
               grams: tuple[np.ndarray, np.ndarray] | None = None) -> RelaxationResult:
    """Minimise the Shor dual phi for every sample; blocks (N, d, m), forces (S, N, d) normalised.

    The compiled kernel (kernels/shor.py) runs the Newton path of shor_bound_numpy sample by sample,
    by default with a -tau log det(M - I) barrier term too: where the relaxation is not tight the
    dual optimum lies on the edge of M - I > 0, where the multiplier barrier alone stalls. With logdet=False and
    max_iter=MAX_ITER it is the same path as the numpy reference. Newton steps stop when the
    barrier's own gap is below PATH_GAP x max(phi, FLOOR), so a bound of zero (no compensating force
    possible) is reached as closely as a bound of one. follows (S,): True where a sample continues
    the previous one's trial; those after a sample the path did not make tight get fewer steps
    (LITE_STEPS). None: every sample gets max_iter. memory (2,) float: where the path of the
    previous call ended, for a call that continues it (updated here); None: a first call. warm: a
    sample that continues a tight one first tries the dual polish from its multipliers
    (kernels/shor.py, shor_path; the engine's choice for wrench problems). grams:
    :func:`contact_grams` of these blocks, where the caller kept them; None: computed here.
    """
    gram, live = contact_grams(blocks) if grams is None else grams
    lin = np.ascontiguousarray(np.einsum("ndm,snd->snm", blocks, forces))
    const = np.zeros(lin.shape[:2])
    shor_path = kernel("shor_path")
    phi, y, mu, iterations = shor_path(gram, lin, const, live, max_iter, PATH_GAP, FLOOR, TAU_FACTOR, TAU_START,
                                       POLISH_BELOW if polish else 0.0, logdet,
                                       np.zeros(forces.shape[0], dtype=bool) if follows is None else follows,
                                       LITE_STEPS, FULL_EVERY, CERTIFIED_GAP, warm,
                                       *(() if memory is None else (memory,)))
    candidate = ray_to_boundary(blocks, forces, y)
    bound = np.maximum(phi, (candidate**2).sum(axis=1))
    return RelaxationResult(upper_bound=bound, candidate=candidate, maximiser=y, multipliers=mu,
                            iterations=iterations)


def contact_grams(blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """G_i = A_i^T A_i per contact, (N, m, m) C-contiguous, and whether each constrains z at
    all (trace above LIVE), (N,) bool: what the root relaxation needs of the blocks (N, d, m)
    alone, the same for every sample of a group."""
    gram = np.ascontiguousarray(np.einsum("ndm,ndk->nmk", blocks, blocks))
    return gram, np.einsum("nmm->n", gram) > LIVE


def shor_bound_numpy(blocks: np.ndarray, forces: np.ndarray, *, max_iter: int = MAX_ITER,
                     path_gap: float = PATH_GAP, floor: float = FLOOR) -> RelaxationResult:
    """The same Newton path as shor_bound(polish=False), batched over samples in numpy: the
    readable reference for the compiled kernel, and the measure of what compiling it gains."""
    s = forces.shape[0]
    n, _, m = blocks.shape
    gram = np.einsum("ndm,ndk->nmk", blocks, blocks)                 # G_i
    lin = np.einsum("ndm,snd->snm", blocks, forces)                   # c_i
    live = np.einsum("nmm->n", gram) > LIVE                          # contacts that constrain z
    mu = np.where(live, 2.0, 0.0) * np.ones((s, 1))                   # M = 2 I: inside the domain
    tau = np.full(s, TAU_START)
    iterations = np.zeros(s, dtype=np.int64)
    active = np.arange(s)
    eye = np.eye(m)
    for _ in range(max_iter):
        if active.size == 0:
            break
        mu_a, tau_a, lin_a = mu[active], tau[active], lin[active]
        y, phi, shifted = _dual_point(gram, lin_a, mu_a, eye)
        g = np.einsum("sm,nmk,sk->sn", y, gram, y) - np.einsum("snm,sm->sn", lin_a, y)
        v = 2.0 * np.einsum("nmk,sk->snm", gram, y) - lin_a
        solved = solve_batched(shifted, np.swapaxes(v, 1, 2))         # (M - I)^{-1} V^T
        hess = 0.5 * np.einsum("snm,smk->snk", v, solved)
        safe_mu = np.where(live, mu_a, 1.0)
        grad = np.where(live, -g - tau_a[:, None] / safe_mu, 0.0)
        hess += np.einsum("s,sn,nk->snk", tau_a, np.where(live, 1.0 / safe_mu**2, 1.0), np.eye(n))
        hess[:, ~live, :] = 0.0
        hess[:, :, ~live] = 0.0
        hess[:, ~live, ~live] = 1.0
        step = -solve_batched(hess, grad[:, :, None])[:, :, 0]
        decrement = -np.sum(grad * step, axis=1)
        value = phi - tau_a * np.sum(np.where(live, np.log(safe_mu), 0.0), axis=1)
        alpha = _line_search(gram, lin_a, mu_a, step, value, decrement, tau_a, live, eye)
        mu[active] = mu_a + alpha[:, None] * step
        iterations[active] += 1
        # Only a full step that leaves a small Newton decrement (in units of tau) is back on the
        # central path; partial steps stay at this tau.
        centred = (alpha == 1.0) & (decrement <= n * tau_a)
        tau[active] = np.where(centred, tau_a * TAU_FACTOR, tau_a)
        done = centred & (n * tau_a < path_gap * np.maximum(phi, floor)) | (alpha == 0.0)
        active = active[~done]
    y, phi, _ = _dual_point(gram, lin, mu, eye)
    candidate = ray_to_boundary(blocks, forces, y)
    bound = np.maximum(phi, np.sum(candidate**2, axis=1))
    return RelaxationResult(upper_bound=bound, candidate=candidate, maximiser=y, multipliers=mu,
                            iterations=iterations)


def solve_batched(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve a stack of systems; singular ones (rare, at the edge of the domain) by least squares."""
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return np.linalg.pinv(a) @ b


def _dual_point(gram, lin, mu, eye):
    """y = (M - I)^{-1} b / 2, phi = b . y / 2 and M - I for each sample."""
    shifted = np.einsum("sn,nmk->smk", mu, gram) - eye
    b = np.einsum("sn,snm->sm", mu, lin)
    y = 0.5 * solve_batched(shifted, b[:, :, None])[:, :, 0]
    return y, 0.5 * np.sum(b * y, axis=1), shifted


def _line_search(gram, lin, mu, step, value, decrement, tau, live, eye, halvings: int = 40):
    """Largest step 0.99-to-the-boundary of mu > 0, keeping M - I positive definite and
    decreasing the barrier function (Armijo); 0 where none is found."""
    ratio = np.where(step < 0, -mu / np.where(step < 0, step, -1.0), np.inf)
    alpha = np.minimum(1.0, 0.99 * np.min(np.where(live, ratio, np.inf), axis=1))
    accepted = np.zeros(mu.shape[0], dtype=bool)
    result = np.zeros(mu.shape[0])
    for _ in range(halvings):
        todo = np.flatnonzero(~accepted)
        if todo.size == 0:
            break
        trial = mu[todo] + alpha[todo, None] * step[todo]
        shifted = np.einsum("sn,nmk->smk", trial, gram) - eye
        pd = np.linalg.eigvalsh(shifted)[:, 0] > 0
        ok = np.zeros(todo.size, dtype=bool)
        if np.any(pd):
            sub = todo[pd]
            _, phi, _ = _dual_point(gram, lin[sub], trial[pd], eye)
            logs = np.sum(np.where(live, np.log(np.where(live, trial[pd], 1.0)), 0.0), axis=1)
            new = phi - tau[sub] * logs
            ok[pd] = new <= value[sub] - 1e-4 * alpha[sub] * decrement[sub] + 1e-15 * np.abs(value[sub])
        result[todo[ok]] = alpha[todo[ok]]
        accepted[todo[ok]] = True
        alpha[todo[~ok]] *= 0.5
    return result


def zero_bound(blocks: np.ndarray, forces: np.ndarray) -> float | None:
    """A bound on |z|^2 that proves f_c = 0 optimal where it is the only feasible point, or None.

    Every feasible z has c_i . z >= |A_i z|^2 >= 0 (c_i = A_i^T f_i). If some y >= 1 has
    C^T y = r, then |z|^2 = sum |A_i z|^2 <= sum c_i . z <= sum y_i c_i . z = r . z <= |r| |z|,
    so |z|^2 <= |r|^2: with r = 0 only f_c = 0 is feasible (Stiemke's alternative). A small LP
    finds y; the bound is computed from the y it returns, so the LP's tolerances cannot make it
    wrong. The Shor bound only approaches 0 in the limit in such cases.
    """
    from scipy.optimize import linprog

    cone = np.einsum("ndm,nd->nm", blocks, forces)
    cone = cone[np.linalg.norm(cone, axis=1) > 0]
    if cone.shape[0] == 0 or np.linalg.matrix_rank(cone) < blocks.shape[2]:
        return None
    found = linprog(np.zeros(cone.shape[0]), A_eq=cone.T, b_eq=np.zeros(cone.shape[1]),
                    bounds=[(1.0, None)] * cone.shape[0], method="highs")
    if found.status != 0:
        return None
    residual = cone.T @ np.maximum(found.x, 1.0)
    return float(residual @ residual)
