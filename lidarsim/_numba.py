"""numba as every compiled LIDAR kernel imports it (`from hdtsim.lidarsim._numba import numba`), so
its threading layer and its on-disk cache are chosen before the first kernel is decorated.

numba's OpenMP layer spin-waits between parallel regions: next to Dr.Jit's own worker threads (and
on a shared 2-core machine) that made the parallel kernels 2-4x SLOWER than one thread (measured,
docs/lidar.md). The built-in work queue sleeps instead; NUMBA_THREADING_LAYER still overrides.

The kernels' compiled code (`cache=True`) goes to one stable place outside the source tree:
$NUMBA_CACHE_DIR when set, else ~/.cache/hdtsim/numba. It survives a reinstall, is shared by every
process of the user on the machine (campaign workers, test sessions), and is filled once by
`python -m hdtsim.lidarsim.precompile` (`make venv` runs it). The choice is exported as
NUMBA_CACHE_DIR, so child processes use the same cache. HDTSIM_CACHE (target builds) does not move
it: the tests give every session its own HDTSIM_CACHE, and compiled code is keyed by the kernel's
source file and its modification time, so sharing it cannot mix versions.
"""
from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """The numba cache directory of the LIDAR kernels (see the module docstring)."""
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env)
    return Path.home() / ".cache" / "hdtsim" / "numba"


_dir = cache_dir()
os.environ["NUMBA_CACHE_DIR"] = str(_dir)

import numba  # noqa: E402  (after NUMBA_CACHE_DIR: numba reads it at import)

numba.config.CACHE_DIR = str(_dir)  # numba imported earlier by someone else: the locator reads this
if "NUMBA_THREADING_LAYER" not in os.environ and numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "workqueue"

__all__ = ["numba", "cache_dir"]
