"""IFDT solvers: the convex relaxation (certificate), IPOPT, the batched solver, global search."""

# before any solver module imports numba: a read-only install needs another cache folder
from ..numba_cache import ensure_cache_dir

ensure_cache_dir()
