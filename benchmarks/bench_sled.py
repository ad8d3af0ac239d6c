"""Sled benchmark: time to simulate every instrument for the whole hdt1b run (trajectory, LN-200 IMU,
LDM, Q-flex), to write the run's files, and the size of each record.

    .venv/bin/python benchmarks/bench_sled.py
"""
from __future__ import annotations

import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import yaml


def _sections(name: str):
    from hdtsim.sled.config import InstrumentsConfig, SledConfig
    from hdtsim.targets.config import TargetConfig

    raw = yaml.safe_load((Path(__file__).resolve().parents[1] / "campaign" / "scenarios" / f"{name}.yaml").read_text())
    return (TargetConfig.model_validate(raw["target"]), SledConfig.model_validate(raw.get("sled") or {}),
            InstrumentsConfig.model_validate(raw.get("instruments") or {}), int(raw.get("seed", 0)))


def main(repeats: int = 3) -> None:
    from hdtsim.core.rundir import RunDir
    from hdtsim.sled.simulate import simulate_sled, write_sled_run
    from hdtsim.targets.truth import build_truth

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for name in ("hdt1b", "small"):
        tc, sc, ic, seed = _sections(name)
        truth = build_truth(tc)
        totals, cpus, parts = [], [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            res = simulate_sled(sc, ic, truth, seed)
            totals.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            parts.append(res.seconds)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            write_sled_run(RunDir(Path(tmp)), res, sc)
            t_write = time.perf_counter() - t0
            size = sum(p.stat().st_size for p in Path(tmp).rglob("*") if p.is_file())
        med = {k: statistics.median(p[k] for p in parts) for k in parts[0]}
        dur = res.trajectory.t_end_s - res.trajectory.t_start_s
        print(f"{name}: {dur:.2f} s run; simulate {statistics.median(totals):.3f} s wall, "
              f"{statistics.median(cpus):.3f} s CPU median of {repeats} (the first also pays numba's set-up) "
              f"(trajectory {med['trajectory']:.3f}, imu {med['imu']:.3f}, ldm {med['ldm']:.3f}, "
              f"qflex {med['qflex']:.3f}); write {t_write:.3f} s, {size / 1e6:.1f} MB")
        print(f"  records: {len(res.imu['t_s'])} IMU, {len(res.ldm['t_s'])} LDM, {len(res.qflex['t_s'])} x "
              f"{res.qflex['specific_force_m_s2'].shape[1]} Q-flex, {len(res.trajectory.knots_s)} knots; "
              f"peak {res.facts['peak_speed_m_s']:.2f} m/s, window start {res.facts['speed_at_window_start_m_s']:.2f} m/s, "
              f"rest at z = {res.facts['rest_position_z_m']:.1f} m")


if __name__ == "__main__":
    main()
