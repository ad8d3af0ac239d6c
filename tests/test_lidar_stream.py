"""The LIDAR tables written while the scan runs (lidarsim.io.LidarTableWriter): the same bytes as
writing the whole record at the end, the same values whatever the row-group size, and a peak RSS
that does not grow with the pulse count."""
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lidar_helpers import exact_cfg, small_geometry, static_pose_fn

FILES = ("sensors/lidar.parquet", "truth/lidar_truth.parquet", "truth/lidar_returns_truth.parquet",
         "truth/lidar_truth_parts.parquet")


def _scan_both(tmp_path, rows=None):
    from hdtsim.core.rundir import RunDir
    from hdtsim.lidarsim.io import LidarTableWriter, write_lidar_record
    from hdtsim.lidarsim.pattern import scan_pulses
    from hdtsim.lidarsim.scan import simulate_scan

    geom = small_geometry("analytic")
    cfg = exact_cfg(scan={"samples_per_line": 60, "lines_per_frame": 20, "line_period_s": 60 / 8000},
                    frames_per_batch=1)
    fn = static_pose_fn([0.0, 1.5, 0.0])
    pulses = scan_pulses(cfg.scan, 0.0, 3 * 20 * 60 / 8000 - 1e-6)  # three frames
    rec = simulate_scan(cfg, geom, pulses, fn, seed=3)
    a, b = RunDir(tmp_path / "whole"), RunDir(tmp_path / "stream")
    write_lidar_record(a, rec, metadata={"seed": "3"})
    w = LidarTableWriter(b, metadata={"seed": "3"}, rows=rows)
    rec2 = simulate_scan(cfg, geom, pulses, fn, seed=3, sink=w)
    w.close()
    assert rec2.stats["n_returns"] == rec.stats["n_returns"] > 0
    assert not rec2.returns
    return rec, a, b


def test_streamed_tables_are_byte_identical_to_the_whole_record(tmp_path):
    _, a, b = _scan_both(tmp_path)
    for rel in FILES:
        assert hashlib.sha256((a.root / rel).read_bytes()).digest() == \
            hashlib.sha256((b.root / rel).read_bytes()).digest(), rel


def test_small_row_groups_keep_every_value(tmp_path):
    import pyarrow.parquet as pq

    rec, a, b = _scan_both(tmp_path, rows=500)
    for rel in FILES:
        ta, tb = pq.read_table(a.root / rel), pq.read_table(b.root / rel)
        assert pq.ParquetFile(b.root / rel).metadata.num_row_groups == max(1, -(-ta.num_rows // 500)), rel
        assert ta.schema.equals(tb.schema, check_metadata=True), rel
        for name in ta.column_names:
            assert np.array_equal(ta.column(name).to_numpy(), tb.column(name).to_numpy(), equal_nan=True), (rel, name)


def test_aborted_writer_leaves_no_files(tmp_path):
    from hdtsim.core.rundir import RunDir
    from hdtsim.lidarsim.io import LidarTableWriter

    run = RunDir(tmp_path / "r")
    w = LidarTableWriter(run)
    w.abort(RuntimeError("scan failed"))
    assert not [p for p in run.root.rglob("*.parquet")] and not [p for p in run.root.rglob("*.tmp")]


_CHILD = """
import resource, sys
from hdtsim.lidarsim import io
io.ROW_GROUP_ROWS = 8192
from hdtsim.campaign.cli import main
sys.argv = ["hdtsim"] + sys.argv[1:]
try:
    main()
except SystemExit as e:
    if e.code:
        raise
print("PEAK_RSS_KB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""
# a dense raster on the small scene: 50 000 pulses a 0.8 s frame, one sub-ray, one frame per batch
_DENSE = ["--set", "lidar.scan.prf_hz=62500", "--set", "lidar.scan.samples_per_line=500",
          "--set", "lidar.scan.line_period_s=0.008", "--set", "lidar.scan.lines_per_frame=100",
          "--set", "lidar.beam.n_subrays=1", "--set", "lidar.frames_per_batch=1"]
RSS_GROWTH_BOUND_MB = 60.0  # measured: +32 MB streamed, +122 MB holding the record (50 000 -> 200 000 pulses)


def _peak_rss_mb(out: Path, frames: int) -> tuple[float, int]:
    t0 = 2.4
    cmd = [sys.executable, "-c", _CHILD, "scan", "small", "--out", str(out), *_DENSE,
           "--set", f"lidar.scan.start_s={t0}", "--set", f"lidar.scan.stop_s={t0 + 0.8 * frames - 1e-3}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    kb = [int(x.split()[1]) for x in res.stdout.splitlines() if x.startswith("PEAK_RSS_KB")]
    pulses = json.loads((out / "manifest.json").read_text())["extra"]["lidar"]["pulses"]
    return kb[0] / 1024, pulses


@pytest.mark.slow
def test_peak_rss_does_not_grow_with_pulse_count(tmp_path):
    small, n1 = _peak_rss_mb(tmp_path / "n", 1)
    large, n4 = _peak_rss_mb(tmp_path / "4n", 4)
    assert n4 >= 3.9 * n1 and n1 >= 40_000
    assert large - small < RSS_GROWTH_BOUND_MB, (small, large, n1, n4)
