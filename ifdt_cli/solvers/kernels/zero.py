"""A proof that f_c = 0 is the only feasible point, in compiled code: where no ascent finds a
positive point, a tree could never close (its bound tends to 0 only in the limit), so this comes
first. The alternative of relaxation.zero_bound, without its LP.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .linalg import cho_solve, cholesky
from .local import contact_terms

#: the supports of the weights are enumerated (2^N small least squares) up to this many contacts;
#: beyond, only the weights y = 1 are tried
ZERO_CONTACTS = 10


@njit(cache=True, error_model="numpy")
def zero_proof(blocks, forces):
    """A bound on |z|^2 from weights y >= 1 that make r = sum_i y_i c_i small (c_i = A_i^T f_i).

    Every feasible z has c_i . z >= |A_i z|^2 >= 0 and sum_i |A_i z|^2 = |z|^2 (the blocks of an
    orthonormal basis), so |z|^2 <= sum_i y_i c_i . z = r . z <= |r| |z|: |z|^2 <= |r|^2 for any
    y >= 1. With y = 1 + x, x >= 0 minimises |C^T (1 + x)| (non-negative least squares), whose
    optimum is reached on a support of linearly independent c_i: each support's least squares is
    solved and kept where its x is >= 0. The bound is computed from the y found, so rounding in
    the search cannot make it wrong; it proves f_c = 0 where it is about 1e-30.

    Parameters
    ----------
    blocks, forces : ndarray
        One normalised sample: the blocks A_i (N, d, m) of an orthonormal null-space basis and
        the forces f_i (N, d).

    Returns
    -------
    float
        The bound |r|^2 (normalised, like |z|^2).
    """
    n, d, m = blocks.shape
    c = np.empty((n, m))
    contact_terms(blocks, forces, np.zeros(m), np.empty(n), c)   # the gradients at 0: -c_i
    base = np.zeros(m)
    for i in range(n):
        for p in range(m):
            c[i, p] = -c[i, p]
            base[p] += c[i, p]
    best = 0.0
    for p in range(m):
        best += base[p] ** 2
    if n > ZERO_CONTACTS:
        return best
    index = np.empty(n, dtype=np.int64)
    r = np.empty(m)
    for mask in range(1, 1 << n):
        k = 0
        for i in range(n):
            if (mask >> i) & 1:
                index[k] = i
                k += 1
        gram = np.empty((k, k))
        low = np.empty((k, k))
        rhs = np.empty(k)
        x = np.empty(k)
        for a in range(k):
            s = 0.0
            for p in range(m):
                s -= c[index[a], p] * base[p]
            rhs[a] = s
            for b in range(a + 1):
                s = 0.0
                for p in range(m):
                    s += c[index[a], p] * c[index[b], p]
                gram[a, b] = s
                gram[b, a] = s
        if not cholesky(gram, low):
            continue
        cho_solve(low, rhs, x)
        if not np.all(x >= 0.0):
            continue
        for p in range(m):
            r[p] = base[p]
        for a in range(k):
            for p in range(m):
                r[p] += x[a] * c[index[a], p]
        value = 0.0
        for p in range(m):
            value += r[p] ** 2
        best = min(best, value)
    return best
