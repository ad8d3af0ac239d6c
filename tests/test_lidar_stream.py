"""The LIDAR tables written while the scan runs (lidarsim.io.LidarTableWriter): the same bytes as
writing the whole record at the end, the same values whatever the row-group size; batches bounded by
a sub-ray budget (frames split across batches) with every value of the unsplit scan; and a peak RSS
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


def test_batch_bounds_cover_the_scan_in_pieces_of_at_most_the_budget():
    from hdtsim.lidarsim.scan import batch_bounds

    frame = np.repeat(np.arange(5, 10), [7, 3, 12, 1, 9])  # 5 frames of 7, 3, 12, 1, 9 pulses
    first = np.unique(frame, return_index=True)[1]
    for fpb in (1, 2, 4, 64):
        for cap in (1, 2, 5, 8, 100):
            b = batch_bounds(first, len(frame), fpb, cap)
            assert b[0][0] == 0 and b[-1][1] == len(frame)
            assert all(hi0 == lo1 for (_, hi0, _), (lo1, _, _) in zip(b, b[1:]))  # consecutive, no gap
            assert all(0 < hi - lo <= cap for lo, hi, _ in b)
            for lo, hi, _ in b:  # never more than fpb frames a batch
                assert len(np.unique(frame[lo:hi])) <= fpb
            done = [d for _, _, d in b]
            assert done == sorted(done) and done[-1] == 5
            for lo, hi, d in b:  # the frames complete once the batch is done
                assert d == len(np.unique(frame[:hi])) - (hi < len(frame) and frame[hi] == frame[hi - 1])
    assert batch_bounds(first, len(frame), 2, 10 ** 6) == [(0, 10, 2), (10, 23, 4), (23, 32, 5)]  # whole frames
    assert batch_bounds(np.zeros(0, np.int64), 0, 4, 10) == []


@pytest.mark.parametrize("scan, window", [
    ({}, (12.3, 14.05)),  # the LRI default, the last frame partial
    ({"direction": "unidirectional", "frame_retrace_s": 0.05}, (0.0, 2.0)),
    ({"samples_per_line": 7, "lines_per_frame": 3, "line_period_s": 0.001, "prf_hz": 9000}, (-3.3, -1.0)),
    ({"samples_per_line": 10, "lines_per_frame": 4, "line_period_s": 0.01, "prf_hz": 1000}, (5.0, 5.16)),  # exact frames
    ({}, (1.0, 1.0)),  # no pulse
])
def test_pulse_schedule_builds_the_pulses_of_scan_pulses(scan, window):
    from hdtsim.lidarsim.config import ScanConfig
    from hdtsim.lidarsim.pattern import pulse_schedule, scan_pulses

    cfg = ScanConfig.model_validate(scan)
    ref = scan_pulses(cfg, *window)
    sch = pulse_schedule(cfg, *window)
    assert len(sch) == len(ref)
    for got, want in zip(sch.frame_starts(), ref.frame_starts()):
        assert np.array_equal(got, want)
    cuts = [0, 1, 17, len(ref) // 3, len(ref) - 2, len(ref)]
    cuts = sorted({min(max(c, 0), len(ref)) for c in cuts})
    pieces = [sch.take(slice(a, b)) for a, b in zip(cuts, cuts[1:])] or [sch.take(slice(0, 0))]
    for name in ("pulse", "t", "frame", "line", "sample", "az_cmd_rad", "el_cmd_rad"):
        got = np.concatenate([getattr(p, name) for p in pieces])
        want = getattr(ref, name)
        assert got.dtype == want.dtype and np.array_equal(got, want), name


def test_pulses_per_batch_is_the_budget_in_packets_of_16_pulses():
    from hdtsim.lidarsim.config import LidarConfig
    from hdtsim.lidarsim.scan import pulses_per_batch

    cfg = LidarConfig(max_subrays_per_batch=2 ** 19)
    assert pulses_per_batch(cfg, 19) == 27584 and 27584 * 19 <= 2 ** 19 < 27600 * 19
    assert pulses_per_batch(cfg, 1) == 2 ** 19
    assert 4 * 5000 * 19 <= pulses_per_batch(cfg, 19) * 19  # the default raster's batch stays whole
    small = LidarConfig(max_subrays_per_batch=2 ** 14, beam={"n_subrays": 9919, "divergence_mrad": 2.0})
    assert pulses_per_batch(small, 9919) == 1  # at least one whole pulse
    with pytest.raises(Exception, match="max_subrays_per_batch"):
        LidarConfig(max_subrays_per_batch=1000)


@pytest.mark.parametrize("raster, frames, fpb", [((60, 20), 3, 3), ((100, 100), 2, 1)])
def test_frames_split_across_batches_give_the_same_record(raster, frames, fpb):
    """A sub-ray budget below a batch's frames (frames cut into 2 and 5 pieces) changes no value of
    any table: the mirror, encoder and range noise streams are per frame and continue across the
    pieces; the receiver noise is keyed by pulse."""
    from hdtsim.lidarsim.config import LidarConfig
    from hdtsim.lidarsim.pattern import pulse_schedule, scan_pulses
    from hdtsim.lidarsim.scan import batch_bounds, pulses_per_batch, simulate_scan

    ns, nl = raster
    geom = small_geometry("analytic")
    base = {"noise": True, "beam": {"divergence_mrad": 2.0, "n_subrays": 7}, "frames_per_batch": fpb,
            "scan": {"samples_per_line": ns, "lines_per_frame": nl, "line_period_s": ns / 8000}}
    whole = LidarConfig.model_validate({**base, "max_subrays_per_batch": 2 ** 30})
    split = LidarConfig.model_validate({**base, "max_subrays_per_batch": 2 ** 14})
    fn = static_pose_fn([0.0, 1.5, 0.0])
    pulses = scan_pulses(whole.scan, 0.0, frames * nl * ns / 8000 - 1e-6)
    first = pulses.frame_starts()[1]
    cuts = batch_bounds(first, len(pulses), fpb, pulses_per_batch(split, 7))
    assert len(cuts) > len(batch_bounds(first, len(pulses), fpb, pulses_per_batch(whole, 7)))
    assert any(len(np.unique(pulses.frame[lo:hi])) > 1 or hi - lo < ns * nl for lo, hi, _ in cuts)
    ticks = []
    a = simulate_scan(whole, geom, pulses, fn, seed=11)
    sch = pulse_schedule(whole.scan, 0.0, frames * nl * ns / 8000 - 1e-6)  # built batch by batch
    b = simulate_scan(split, geom, sch, fn, seed=11, ticks=lambda d, n: ticks.append((d, n)))
    assert ticks[-1] == (frames, frames) and len(ticks) == len(cuts)
    assert a.stats["n_returns"] == b.stats["n_returns"] > 100
    for name in ("returns", "truth", "returns_truth", "parts_truth"):
        ta, tb = getattr(a, name), getattr(b, name)
        assert ta.keys() == tb.keys()
        for k in ta:
            assert ta[k].dtype == tb[k].dtype and np.array_equal(ta[k], tb[k], equal_nan=True), (name, k)


_CHILD = """
import sys
from hdtsim.lidarsim import io
io.ROW_GROUP_ROWS = 8192
from hdtsim.campaign.cli import main
sys.argv = ["hdtsim"] + sys.argv[1:]
try:
    main()
except SystemExit as e:
    if e.code:
        raise
# VmHWM, the peak of this process's own memory map: ru_maxrss would carry the parent's (pytest's,
# ~600 MB with the built target) across fork and exec on Linux, and hide the scan's
print("PEAK_RSS_KB", next(int(ln.split()[1]) for ln in open("/proc/self/status") if ln.startswith("VmHWM")))
"""
# a dense raster on the small scene: 50 000 pulses a 0.8 s frame, one sub-ray, 4 frames a group cut into
# batches of the budget's 16 384 sub-rays (= pulses): every frame is split across 4 batches
_DENSE = ["--set", "lidar.scan.prf_hz=62500", "--set", "lidar.scan.samples_per_line=500",
          "--set", "lidar.scan.line_period_s=0.008", "--set", "lidar.scan.lines_per_frame=100",
          "--set", "lidar.beam.n_subrays=1", "--set", "lidar.frames_per_batch=4",
          "--set", "lidar.max_subrays_per_batch=16384"]
# measured (2-core machine, 2026-12-18): peak RSS 354 MB at 50 000 pulses, 360 MB at 400 000 (+6 MB for 8x
# the pulses; before the pulse schedule and the sub-ray budget: +32 MB for 4x with one frame a batch, and
# +122 MB holding the record). A scan holding its 44 B/pulse pulse table again: +21 MB here (measured).
RSS_GROWTH_BOUND_MB = 12.0


def _peak_rss_mb(out: Path, frames: int) -> tuple[float, int]:
    t0 = 2.4
    cmd = [sys.executable, "-c", _CHILD, "scan", "small", "--out", str(out), *_DENSE,
           "--set", f"lidar.scan.start_s={t0}", "--set", f"lidar.scan.stop_s={t0 + 0.8 * frames - 1e-3}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    kb = [int(x.split()[1]) for x in res.stdout.splitlines() if x.startswith("PEAK_RSS_KB")]
    manifest = json.loads((out / "manifest.json").read_text())
    # a CAD build in the process (an empty target cache) would dwarf the scan's memory
    assert manifest["extra"]["target_cached"] is True
    return kb[0] / 1024, manifest["extra"]["lidar"]["pulses"]


@pytest.mark.slow
def test_peak_rss_does_not_grow_with_pulse_count(tmp_path, small_run):
    """At a fixed batch budget the peak RSS of `hdtsim scan` is the process's base plus one batch plus
    the pending row groups (8 192 rows a table here): 8x the pulses add (almost) nothing. (small_run:
    the target is built into the session's cache first, so both scans load it from there.)"""
    small, n1 = _peak_rss_mb(tmp_path / "n", 1)
    large, n8 = _peak_rss_mb(tmp_path / "8n", 8)
    assert n8 >= 7.9 * n1 and n1 >= 40_000
    assert large - small < RSS_GROWTH_BOUND_MB, (small, large, n1, n8)
