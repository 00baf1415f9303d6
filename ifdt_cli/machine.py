"""What this machine gives the process: the cores it may run on (the default of ``--jobs`` and
the number of kernels compiled side by side on a first run)."""

from __future__ import annotations

import os


def usable_cores() -> int:
    """The number of cores this process may use (its CPU affinity where the system has one), at
    least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)
