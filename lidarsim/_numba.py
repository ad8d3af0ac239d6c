"""numba as every compiled LIDAR kernel imports it (`from hdtsim.lidarsim._numba import numba`), so
its threading layer is chosen before the first parallel kernel runs.

numba's OpenMP layer spin-waits between parallel regions: next to Dr.Jit's own worker threads (and
on a shared 2-core machine) that made the parallel kernels 2-4x SLOWER than one thread (measured,
docs/lidar.md). The built-in work queue sleeps instead; NUMBA_THREADING_LAYER still overrides.
"""
from __future__ import annotations

import os

import numba

if "NUMBA_THREADING_LAYER" not in os.environ and numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "workqueue"

__all__ = ["numba"]
