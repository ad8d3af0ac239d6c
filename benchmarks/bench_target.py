"""Target build benchmark: cold and cached build time of the hdt1b target, and the triangle count
and measured deviation at two tessellation tolerances.

    .venv/bin/python benchmarks/bench_target.py
"""
from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["HDTSIM_CACHE"] = str(Path(tmp) / "cache")
        from hdtsim.campaign.scenario import load_scenario
        from hdtsim.core.rundir import RunDir
        from hdtsim.targets.build import build_target_into_run
        from hdtsim.targets.cad import build_parts
        from hdtsim.targets.mesh import tessellate_within

        sc = load_scenario("hdt1b")
        print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}")
        t0 = time.perf_counter()
        res = build_target_into_run(sc.target, RunDir(Path(tmp) / "cold"), sc.seed)
        cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        res2 = build_target_into_run(sc.target, RunDir(Path(tmp) / "warm"), sc.seed)
        warm = time.perf_counter() - t0
        assert not res.cached and res2.cached
        tim = res.build_timings_s
        print(f"hdt1b target cold build: {cold:.2f} s (cad {tim['cad']:.2f}, tessellate {tim['tessellate']:.2f}, "
              f"json+ply {tim['json_ply']:.2f}, step {tim['step']:.2f}); budget 20 s")
        print(f"hdt1b target cached build: {warm:.3f} s; budget 1 s")
        parts = build_parts(sc.target)
        for tol in (0.02, 0.005):
            t0 = time.perf_counter()
            mesh, dev, defl = tessellate_within(parts, tol)
            dt = time.perf_counter() - t0
            print(f"tolerance {tol * 1000:5.1f} mm: {mesh.n_triangles:7d} triangles "
                  f"({int(sum(mesh.part_id == p.id for p in parts if p.kind == 'hemisphere').sum()):6d} on hemispheres), "
                  f"max deviation {dev.max_m * 1000:.2f} mm (hemispheres {dev.by_kind_m['hemisphere'] * 1000:.2f} mm), "
                  f"{dt:.2f} s")


if __name__ == "__main__":
    main()
