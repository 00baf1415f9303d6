"""Virtual Linkage model (Williams and Khatib; paper eq. 4): f_m = W^T (W W^T)^+ W f."""

from __future__ import annotations

import numpy as np

from ..grasp import grasp_matrix, normalised_positions
from .base import OK, Method, MethodOutput, register


@register
class VirtualLinkage(Method):
    name = "vl"
    summary = "Virtual Linkage: minimum-norm manipulating forces (pseudo-inverse, eq. 4)"
    defaults = {}
    diagnostic_columns = {"vl_condition": float}

    def solve(self, forces, contact_positions, restart, **options):
        s, n, d = forces.shape
        # Frame shift and length scale do not change eq. (4) but do change its conditioning.
        r, _ = normalised_positions(contact_positions)
        w = grasp_matrix(r)
        gram = w @ w.T
        projector = w.T @ np.linalg.pinv(gram) @ w          # (N*d, N*d), onto range(W^T)
        manipulating = forces.reshape(s, n * d) @ projector.T
        compensating = forces - manipulating.reshape(s, n, d)
        condition = np.full(s, float(np.linalg.cond(gram)))
        return MethodOutput(compensating=compensating, status=np.full(s, OK, dtype=object),
                            diagnostics={"vl_condition": condition})
