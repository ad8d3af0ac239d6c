"""The digicam frame-timing offset against the simulator's truth, per run (docs/metrics.md, "Cause found:
the LED frame timing"; docs/pipeline.md, "Frame timing").

    python benchmarks/digicam_timing.py RUN [RUN ...]            # dt estimated vs true, attitude RMS
    python benchmarks/digicam_timing.py RUN --time 3             # + CPU/wall of chain.digicam_attitude,
                                                                  #   paper rule vs estimate, median of 3

Reads a processed run (or a campaign case kept with `keep: metrics`): the true offset is the LED frame's
mid-exposure time in truth/digicam_truth.parquet minus the LED activation time; the estimate is
products/attitude_frames.parquet's metadata; the attitude RMS is validation/metrics.json's. `--time`
re-runs the chain's digicam stage on the run's recordings (sensors/ only, frames decoded once) with the
run's own pipeline configuration, once per method.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq


def _meta(path: Path) -> dict[str, str]:
    md = pq.read_schema(path).metadata or {}
    return {k.decode(): v.decode() for k, v in md.items()}


def true_offset_s(run: Path) -> float:
    """t_mid(LED frame) - t_LED of the simulated camera (NaN when the truth lacks the LED frame)."""
    p = run / "truth" / "digicam_truth.parquet"
    md = _meta(p)
    led = json.loads(md.get("hdtsim.led_frame", "null"))
    if led is None:
        return float("nan")
    t = pq.read_table(p, columns=["frame_index", "t_s"]).to_pydict()
    fi, ts = np.asarray(t["frame_index"]), np.asarray(t["t_s"])
    return float(ts[np.argmax(fi == led)] - float(md["hdtsim.led_t_s"]))


def row(run: Path) -> dict:
    md = _meta(run / "products" / "attitude_frames.parquet")
    est = float(md.get("hdtsim.frame_time_offset_s", "0"))
    sig = json.loads(md.get("hdtsim.frame_time_offset_sigma_s", "null"))
    out = {"run": str(run), "seed": json.loads((run / "manifest.json").read_text()).get("seed"),
           "method": md.get("hdtsim.frame_timing", "paper"), "true_dt_ms": 1e3 * true_offset_s(run),
           "est_dt_ms": 1e3 * est, "sigma_ms": None if sig is None else 1e3 * sig}
    out["error_ms"] = out["est_dt_ms"] - out["true_dt_ms"]
    m = run / "validation" / "metrics.json"
    if m.exists():
        doc = json.loads(m.read_text())
        tr, sh = doc.get("trajectory", {}), doc.get("shape", {})
        for name in ("truth_truth", "flight_truth"):
            out[f"{name}_att_rms_mrad"] = (tr.get(name) or {}).get("att_rms_mrad")
            out[f"{name}_near_hazard_std_m"] = ((sh.get(name) or {}).get("near_hazard") or {}).get("std_m")
    return out


def time_methods(run: Path, n: int) -> dict[str, tuple[float, float]]:
    """(CPU s, wall s) medians of chain.digicam_attitude per method, on the run's recorded inputs."""
    from hdtsim.campaign.scenario import Scenario
    from hdtsim.pipeline import chain, process as proc

    class _Stop(Exception):
        pass

    cfg = Scenario.model_validate(json.loads((run / "manifest.json").read_text())["config"]).pipeline
    captured: dict = {}
    orig = chain.digicam_attitude

    def grab(*a):
        captured["a"] = a
        raise _Stop

    chain.digicam_attitude = grab
    try:
        with tempfile.TemporaryDirectory() as tmp:  # the run's recordings, its products untouched
            for d in ("sensors",):
                os.symlink(run / d, Path(tmp) / d)
            try:
                proc.process(tmp, cfg)
            except _Stop:
                pass
    finally:
        chain.digicam_attitude = orig
    args = captured["a"][:-1]
    out = {}
    for method in ("paper", "estimate_offset"):
        dc = cfg.digicam
        c = cfg.model_copy(update={"digicam": dc.model_copy(update={
            "frame_timing": dc.frame_timing.model_copy(update={"method": method})})})
        cpu, wall = [], []
        for _ in range(n):
            c0, w0 = time.process_time(), time.perf_counter()
            chain.digicam_attitude(*args, c)
            cpu.append(time.process_time() - c0)
            wall.append(time.perf_counter() - w0)
        out[method] = (float(np.median(cpu)), float(np.median(wall)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--time", type=int, default=0, help="time digicam_attitude per method, median of N")
    a = ap.parse_args(argv)
    print("| seed | method | true dt (ms) | estimated dt (ms) | error (ms) | sigma (ms) | TT att RMS (mrad) | "
          "FT att RMS (mrad) | TT near-hazard std (m) | FT near-hazard std (m) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    f = lambda v, p=3: "–" if v is None else f"{v:.{p}f}"  # noqa: E731
    for run in a.runs:
        r = row(run)
        print(f"| {r['seed']} | {r['method']} | {f(r['true_dt_ms'])} | {f(r['est_dt_ms'])} | {f(r['error_ms'])} | "
              f"{f(r['sigma_ms'])} | {f(r.get('truth_truth_att_rms_mrad'), 2)} | "
              f"{f(r.get('flight_truth_att_rms_mrad'), 2)} | {f(r.get('truth_truth_near_hazard_std_m'))} | "
              f"{f(r.get('flight_truth_near_hazard_std_m'))} |")
        if a.time:
            for method, (cpu, wall) in time_methods(run, a.time).items():
                print(f"  digicam_attitude {method}: {cpu:.2f} s CPU, {wall:.2f} s wall (median of {a.time}; "
                      f"load {os.getloadavg()[0]:.1f}, {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
