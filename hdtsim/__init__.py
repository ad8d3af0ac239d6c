"""hdtsim: synthetic test targets and sensor truth for LIDAR hazard-detection sled tests.

The repository's top-level folders install as subpackages of this one (``hdtsim.core``,
``hdtsim.targets``, ``hdtsim.sled``, ``hdtsim.render``, ``hdtsim.lidarsim``, ``hdtsim.pipeline``,
``hdtsim.validation``, ``hdtsim.campaign``: a setuptools ``package-dir`` mapping, docs/api.md), so
no generic top-level name (``pipeline``, ``render``, ...) is claimed in a user's site-packages.

The public Python API (docs/api.md) is re-exported here lazily, so ``import hdtsim`` stays cheap::

    import hdtsim
    sc = hdtsim.scenario("small", overrides=["seed=3"])
    res = hdtsim.run(sc, "runs/small")
"""
from __future__ import annotations

from pathlib import Path as _Path

try:
    from importlib.metadata import PackageNotFoundError as _NotFound, version as _version

    __version__ = _version("hdtsim")
except _NotFound:  # a bare checkout on sys.path, not installed
    __version__ = "0.1.0+checkout"

# In a source checkout the subpackages are the folders beside this one. When this folder is found
# first on sys.path (the interpreter started in the checkout's root), the subpackages resolve to those
# folders too instead of failing; installed, the package-dir mapping puts them inside this package.
_root = _Path(__file__).resolve().parent.parent
if (_root / "core" / "rundir.py").is_file() and (_root / "pyproject.toml").is_file() \
        and not (_Path(__file__).resolve().parent / "core").is_dir():
    __path__.append(str(_root))  # type: ignore[name-defined]  # noqa: F821

# Every compiled kernel of the package (numba, cache=True) keeps its compiled code in ONE place,
# whichever module first imports numba: $NUMBA_CACHE_DIR, else ~/.cache/hdtsim/numba (lidarsim/_numba.py,
# docs/lidar.md "Compiled code"). numba picks a kernel's cache directory when the kernel is decorated, so
# this must happen before any subpackage is imported; without it the kernels of modules imported before
# lidarsim (sled/, pipeline/ in `hdtsim process`) cached into __pycache__ and missed the warm-up's.
import os as _os
import sys as _sys

if not _os.environ.get("NUMBA_CACHE_DIR"):  # unset or empty (lidarsim._numba.cache_dir reads it the same way)
    _os.environ["NUMBA_CACHE_DIR"] = str(_Path.home() / ".cache" / "hdtsim" / "numba")
if "numba" in _sys.modules:  # imported before hdtsim: it has read its config already
    _sys.modules["numba"].config.CACHE_DIR = _os.environ["NUMBA_CACHE_DIR"]

_API = ("scenario", "run", "target", "simulate", "scan", "digicam", "process", "validate", "read_table",
        "Run", "STAGES")


def __getattr__(name: str):
    if name in _API:
        from hdtsim import api

        return getattr(api, name)
    raise AttributeError(f"module 'hdtsim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
