"""The numba warm-up (lidarsim.precompile): after it, a new process loads every kernel from the cache
and a whole run (every stage) compiles nothing (the warm-up's argument types are the run's)."""
import os
import subprocess
import sys

import pytest

_SCAN_COUNTING_COMPILES = """
import sys
from numba.core import event
n = []
class L(event.Listener):
    def on_start(self, ev):
        d = ev.data["dispatcher"].py_func
        n.append(f"{d.__module__}.{d.__qualname__}{tuple(str(a) for a in ev.data['args'])}")
    def on_end(self, ev): pass
event.register("numba:compile", L())
from hdtsim.campaign.cli import main
sys.argv = ["hdtsim"] + sys.argv[1:]
try:
    main()
except SystemExit as e:
    if e.code:
        raise
print("NUMBA_COMPILES", len(n))
for x in n: print("COMPILED", x)
"""


def test_cache_dir_is_stable_and_exported():
    from hdtsim.lidarsim._numba import cache_dir, numba

    assert os.environ["NUMBA_CACHE_DIR"] == str(cache_dir()) == numba.config.CACHE_DIR


@pytest.mark.slow
def test_after_precompile_a_run_compiles_nothing(tmp_path):
    from hdtsim.lidarsim.precompile import precompile

    precompile()  # fills the cache if it is not (the first time on a machine: a minute or two)
    chk = subprocess.run([sys.executable, "-m", "hdtsim.lidarsim.precompile", "-q", "--check"],
                         capture_output=True, text=True, timeout=600)
    assert chk.returncode == 0, chk.stderr
    res = subprocess.run([sys.executable, "-c", _SCAN_COUNTING_COMPILES, "run", "small", "--out", str(tmp_path / "r"),
                          "--set", "lidar.beam.n_subrays=7", "--set", "lidar.scan.stop_s=4.5"],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    n = [int(x.split()[1]) for x in res.stdout.splitlines() if x.startswith("NUMBA_COMPILES")]
    assert n == [0], res.stdout[-2000:]
