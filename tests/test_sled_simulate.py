"""The sled run end to end: files, schemas, determinism (same seed, same bytes), the CLI."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hdtsim.core.rundir import RunDir, sha256_file
from hdtsim.core.schemas import read_table
from hdtsim.core.sensors import IMU_SCHEMA, LDM_SCHEMA, TRAJECTORY_SCHEMA, accel_ids_from_columns, accel_schema, read_alignment, read_timing
from hdtsim.sled.simulate import simulate_sled, write_sled_run
from hdtsim.targets.truth import build_truth
from test_sled_helpers import load_sections

FILES = ("sensors/imu.parquet", "sensors/ldm.parquet", "sensors/accel.parquet", "sensors/timing.json",
         "sensors/alignment.json", "truth/alignment.json", "truth/trajectory.parquet", "truth/sled.json")


def _run(tmp_path, name, seed):
    tc, sc, ic, _ = load_sections("small")
    res = simulate_sled(sc, ic, build_truth(tc), seed)
    run = RunDir(tmp_path / name)
    write_sled_run(run, res, sc)
    return run, res, sc


def test_same_seed_same_bytes(tmp_path):
    a, res, sc = _run(tmp_path, "a", 7)
    b, _, _ = _run(tmp_path, "b", 7)
    c, _, _ = _run(tmp_path, "c", 8)
    for f in FILES:
        assert sha256_file(a.root / f) == sha256_file(b.root / f), f
    for f in ("sensors/imu.parquet", "sensors/ldm.parquet", "sensors/accel.parquet", "truth/trajectory.parquet"):
        assert sha256_file(a.root / f) != sha256_file(c.root / f), f


def test_files_follow_their_schemas(tmp_path):
    run, res, sc = _run(tmp_path, "r", 1)
    imu = read_table(run.sensors / "imu.parquet", IMU_SCHEMA)
    np.testing.assert_allclose(np.diff(imu["t_s"]), 1 / 400.0, atol=1e-12)
    ldm = read_table(run.sensors / "ldm.parquet", LDM_SCHEMA)
    assert ldm["range_m"].max() <= 700.0
    import pyarrow.parquet as pq

    ids = accel_ids_from_columns(pq.read_schema(run.sensors / "accel.parquet").names)
    assert ids == tuple(a.id for a in sc.bench.accelerometers)
    acc = read_table(run.sensors / "accel.parquet", accel_schema(ids))
    assert len(acc["t_s"]) == len(res.qflex["t_s"])
    traj = read_table(run.truth / "trajectory.parquet", TRAJECTORY_SCHEMA)
    np.testing.assert_allclose(np.diff(traj["t_s"]), 1e-3, atol=1e-12)
    np.testing.assert_allclose(np.column_stack([traj["x_m"], traj["y_m"], traj["z_m"]]),
                               res.trajectory.position_m(traj["t_s"]), atol=1e-12)
    q = np.column_stack([traj[k] for k in ("qx", "qy", "qz", "qw")])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    timing = read_timing(run.sensors / "timing.json")
    ev = res.trajectory.events
    assert timing["led_activation_t_s"] == pytest.approx(ev["window_start"] - 1.0)
    assert timing["rates_hz"] == {"imu": 400.0, "ldm": 100.0, "accel": 1000.0}
    meas, exact = read_alignment(run.sensors / "alignment.json"), read_alignment(run.truth / "alignment.json")
    assert meas.kind == "measured" and exact.kind == "exact"
    assert not np.allclose(meas.poses["imu"].translation_m, exact.poses["imu"].translation_m)
    doc = json.loads((run.truth / "sled.json").read_text())
    assert doc["facts"]["final_speed_m_s"] < 1e-6


def test_cli_simulate_writes_a_complete_run(tmp_path):
    pytest.importorskip("typer")
    from typer.testing import CliRunner

    from hdtsim.campaign.cli import app

    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["simulate", "small", "--out", str(out)])
    assert r.exit_code == 0, r.output
    run = RunDir(out)
    assert run.is_complete()
    for f in FILES:
        assert (out / f).exists(), f
    man = run.read_manifest()
    assert "simulate" in man["stages"] and "sensors/imu.parquet" in man["files"]
    # a profile that cannot stop on the track fails before anything is written
    bad = tmp_path / "bad"
    r = CliRunner().invoke(app, ["simulate", "small", "--out", str(bad), "--set", "sled.profile.brake_decel_m_s2=1.0"])
    assert r.exit_code == 2
    assert "sled.profile" in r.output and not bad.exists()


def test_time_tag_jitter_streams_are_per_instrument():
    """Each instrument's time-tag jitter has its own stream: changing the IMU's rate leaves the LDM's
    and the accelerometers' jitter exactly as it was; the jitter itself has the configured sigma."""
    from stats_helper import assert_normal

    tc, sc, ic, _ = load_sections("small")
    truth = build_truth(tc)
    timing = ic.timing.model_copy(update={"time_tag_sigma_s": 1e-4})
    a = simulate_sled(sc, ic.model_copy(update={"timing": timing}), truth, 5)
    imu_fast = ic.imu.model_copy(update={"rate_hz": 2 * ic.imu.rate_hz})
    b = simulate_sled(sc, ic.model_copy(update={"timing": timing, "imu": imu_fast}), truth, 5)
    assert len(b.imu["t_s"]) > len(a.imu["t_s"])
    np.testing.assert_array_equal(a.ldm["t_tag_s"], b.ldm["t_tag_s"])
    np.testing.assert_array_equal(a.qflex["t_tag_s"], b.qflex["t_tag_s"])
    assert_normal(a.ldm["t_tag_s"] - a.ldm["t_s"], 0.0, 1e-4)
