"""The numba warm-up's list is complete: every `cache=True` kernel of the package is either warmed by
lidarsim.precompile (an entry) or only called from kernels that are (INNER), so a new kernel cannot be
forgotten (it would compile, for seconds to a minute, in the first run after `make venv`)."""
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
from numba.core.caching import NullCache
from numba.core.registry import CPUDispatcher

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("core", "targets", "sled", "render", "lidarsim", "pipeline", "validation", "campaign")


def _kernel_modules() -> list[str]:
    """Every module of the package whose source mentions numba (a kernel cannot be made without it)."""
    mods = []
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            text = f.read_text(encoding="utf-8")
            if "numba" in text or "njit" in text:
                rel = f.relative_to(ROOT).with_suffix("")
                parts = [p for p in rel.parts if p != "__init__"]
                mods.append("hdtsim." + ".".join(parts))
    return mods


def _cached_kernels() -> dict[str, CPUDispatcher]:
    """'pkg.module.name' -> dispatcher of every module-level numba kernel with cache=True."""
    out = {}
    for modname in _kernel_modules():
        mod = importlib.import_module(modname)
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == modname \
                    and not isinstance(obj._cache, NullCache):
                out[f"{modname.removeprefix('hdtsim.')}.{name}"] = obj
    return out


def test_every_cached_kernel_is_warmed_or_only_called_from_warmed_kernels():
    from hdtsim.lidarsim.precompile import INNER, entry_names

    kernels = _cached_kernels()
    entries = entry_names()
    assert len(entries) == len(set(entries))
    assert len(kernels) >= 40, sorted(kernels)  # the scan alone has 25: the walk found the package
    missing = sorted(set(kernels) - set(entries) - set(INNER))
    assert not missing, (f"numba kernels with cache=True not in the warm-up: {missing}; add each to "
                         "lidarsim/precompile.py (_signature_entries() or INNER), see its docstring")
    stale = sorted((set(entries) | set(INNER)) - set(kernels))
    assert not stale, f"warm-up entries naming no cache=True kernel: {stale}"


def test_inner_kernels_are_called_by_the_callers_named_and_reach_an_entry():
    """An INNER kernel's callers must call it (its name among their globals) and lead, through INNER
    kernels, to an entry: then compiling the entries compiles it."""
    from hdtsim.lidarsim.precompile import INNER, entry_names

    kernels = _cached_kernels()
    entries = set(entry_names())
    for name, callers in INNER.items():
        assert callers, name
        short = name.rsplit(".", 1)[1]
        for c in callers:
            assert c in kernels, (name, c)
            code = kernels[c].py_func.__code__
            assert short in code.co_names or short in code.co_freevars, f"{c} does not call {name}"
        seen, todo = set(), list(callers)
        while todo:
            c = todo.pop()
            if c in entries:
                break
            if c in seen:
                continue
            seen.add(c)
            todo.extend(INNER.get(c, ()))
        else:
            pytest.fail(f"{name}: no entry among its callers {callers}")


def test_an_unlisted_kernel_is_caught(tmp_path, monkeypatch):
    """The walk sees a kernel that a module defines (so the coverage test can fail)."""
    from hdtsim.lidarsim import precompile

    kernels = _cached_kernels()
    k = "pipeline.hazards._trimmed_selection_rows"
    assert k in kernels and k in precompile.entry_names()
    monkeypatch.setattr(precompile, "_signature_entries",
                        lambda orig=precompile._signature_entries: [e for e in orig() if e[1] != k.rsplit(".", 1)[1]])
    assert k not in precompile.entry_names()
    assert k in set(kernels) - set(precompile.entry_names()) - set(precompile.INNER)


def test_every_process_uses_one_cache_directory_whatever_imports_first(tmp_path):
    """numba picks a kernel's cache directory when it is decorated: a module that imports numba itself
    (sled/, pipeline/) before lidarsim._numba must still cache where the warm-up put its code."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["HOME"] = str(tmp_path)
    code = ("import hdtsim.sled.imu as m, hdtsim.pipeline.strapdown as s; "
            "print(m.gauss_markov_filter._cache._cache_path); print(s.integrate._cache._cache_path); "
            "from hdtsim.lidarsim._numba import cache_dir; print(cache_dir())")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stderr
    a, b, d = res.stdout.split()
    want = tmp_path / ".cache" / "hdtsim" / "numba"
    assert Path(d) == want
    assert Path(a).parent == want and Path(b).parent == want
