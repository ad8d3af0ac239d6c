"""Hostile configuration input (issue 17): the real CLI in a subprocess over a corpus of bad inputs.

Every case must end in exit status 2 with exactly one `error:` line (the first line of stderr), no
traceback and, for `hdtsim run`, no output directory: the refusal comes before anything is written.
The cases run concurrently (each is a ~0.6 s CLI start-up), under a per-case timeout (a hang fails).
Also here: every numeric field of the schema has both bounds; the resource estimate refuses naming
the field; the YAML limits; plug-in params are finite.
"""
from __future__ import annotations

import os
import subprocess
import sys
import typing
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import pytest

CASE_TIMEOUT_S = 60
SMALL_TEXT = (resources.files("hdtsim.campaign") / "scenarios" / "small.yaml").read_text()
BIG_DIGITS = "7" * 5000


def _bomb(levels: int = 9, width: int = 10) -> str:
    """The "billion laughs": `levels` levels of `width` aliases, 10^9 nodes from about 1 kB."""
    lines = ['  l0: &l0 "lol"']
    for i in range(1, levels + 1):
        lines.append(f"  l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * width) + "]")
    return "pipeline:\n  hazards:\n    params:\n" + "\n".join("    " + ln for ln in lines) + "\n"


def _nested_block(depth: int) -> str:
    return "".join("  " * i + f"k{i}:\n" for i in range(depth)) + "  " * depth + "v: 1\n"


@dataclass
class Case:
    id: str
    command: str = "config"  # "config", "run" or "campaign" (a campaign file, --dry-run)
    sets: list[str] = field(default_factory=list)
    text: str | bytes | None = None  # a scenario file's content (else the built-in `small`)
    scenario: str | None = None  # an explicit SCENARIO argument (a path that is not a file, ...)
    expect: str = ""  # a substring of the error (the field or the file), "" for any
    env: dict[str, str] = field(default_factory=dict)
    extra: list[str] = field(default_factory=list)
    # True: a fresh `python -m hdtsim` process of its own (the issue's cases); False: one driver process
    # runs these through the same entry point, hdtsim.campaign.cli.main, one after another (fast)
    fresh: bool = True


CASES = [
    # --- NaN and infinities everywhere a float is (every comparison with NaN is false)
    Case("nan_light_position", sets=["target.lights.0.position_m=[.nan, 0.4, 0.15]"],
         expect="target.lights.0.position_m"),
    Case("inf_board_corner", sets=["target.boards.0.corner_m=[.inf, 0.8]"], expect="target.boards.0.corner_m",
         fresh=False),
    Case("ninf_hemisphere_centre", sets=["target.hemispheres.0.center_m=[-.inf, 1.22]"],
         expect="target.hemispheres.0.center_m", fresh=False),
    Case("nan_hemisphere_radius", sets=["target.hemispheres.0.radius_m=.nan"], expect="target.hemispheres.0.radius_m",
         fresh=False),
    Case("nan_lidar_mount", sets=["sled.bench.lidar.position_m=[.nan, 0.15, 0.4]"],
         expect="sled.bench.lidar.position_m", fresh=False),
    Case("inf_digicam_mount", sets=["sled.bench.digicam.position_m=[0.25, .inf, 0.4]"],
         expect="sled.bench.digicam.position_m", fresh=False),
    Case("nan_imu_mount", sets=["sled.bench.imu.position_m=[.nan, .nan, .nan]"], expect="sled.bench.imu.position_m",
         fresh=False),
    Case("nan_wall_origin", sets=["target.wall.origin_mrf_m=[-3.0, 0.0, .nan]"], expect="target.wall.origin_mrf_m",
         fresh=False),
    Case("nan_ldm_stand", sets=["target.ldm.range_centre_mrf_m=[.nan, 1.2, 330]"],
         expect="target.ldm.range_centre_mrf_m", fresh=False),
    Case("nan_k1", sets=["digicam.camera.k1=.nan"], expect="digicam.camera.k1", fresh=False),
    Case("huge_k2", sets=["digicam.camera.k2=1e30"], expect="digicam.camera.k2", fresh=False),
    Case("inf_start_s", sets=["lidar.scan.start_s=.inf"], expect="lidar.scan.start_s", fresh=False),
    Case("huge_stop_s", sets=["lidar.scan.stop_s=1e9"], expect="lidar.scan.stop_s", fresh=False),
    Case("huge_led_time", sets=["instruments.timing.led_time_s=-1e12"], expect="instruments.timing.led_time_s",
         fresh=False),
    Case("inf_peak_power", sets=["lidar.radiometry.peak_power_w=.inf"], expect="lidar.radiometry.peak_power_w",
         fresh=False),
    Case("inf_light_radiance", sets=["target.lights.0.radiance_w_per_m2_sr=.inf"],
         expect="target.lights.0.radiance_w_per_m2_sr", fresh=False),
    Case("nan_led_radiance", sets=["digicam.led.radiance_w_per_m2_sr=.nan"],
         expect="digicam.led.radiance_w_per_m2_sr", fresh=False),
    Case("inf_prf", sets=["lidar.scan.prf_hz=.inf"], expect="lidar.scan.prf_hz"),
    Case("nan_in_plugin_params", sets=["pipeline.hazards.params={factor: .nan}"], expect="pipeline.hazards.params",
         fresh=False),
    # --- accepted before, physically absurd
    Case("light_1e9_in_front", sets=["target.lights.6.position_m=[1.0, 1.0, 1e9]"],
         expect="target.lights.6.position_m"),
    Case("n_subrays_1e30", sets=["lidar.beam.n_subrays=1e30"], expect="lidar.beam.n_subrays", fresh=False),
    Case("huge_max_attempts", sets=["target.generator.count=50", "target.generator.max_attempts=1000000000000000"],
         expect="target.generator.max_attempts"),
    Case("huge_gps_week", sets=["instruments.timing.gps_week=1000000000000"], expect="instruments.timing.gps_week",
         fresh=False),
    Case("burn_accel_1e-6", sets=["sled.profile.burn_accel_m_s2=1e-6"], expect="sled.profile.burn_accel_m_s2",
         fresh=False),
    Case("pre_release_1e9", sets=["sled.profile.pre_release_s=1e9"], expect="sled.profile.pre_release_s", fresh=False),
    Case("bin_1e-6", sets=["pipeline.hazards.bin_m=1e-6"], expect="pipeline.hazards.bin_m", fresh=False),
    Case("huge_track", sets=["target.track.length_m=1e9"], expect="target.track.length_m", fresh=False),
    Case("too_many_monuments", sets=["target.track.length_m=5000", "target.track.monument_spacing_m=0.1"],
         expect="target.track.monument_spacing_m", fresh=False),
    Case("huge_generator_seed", sets=["target.generator.seed=1e300"], expect="target.generator.seed", fresh=False),
    Case("time_tag_jitter_1s", sets=["instruments.timing.time_tag_sigma_s=1"],
         expect="instruments.timing.time_tag_sigma_s",
         fresh=False),  # accepted before: the reordered tags crashed the pipeline (exit 70)
    Case("time_tag_jitter_period", sets=["instruments.timing.time_tag_sigma_s=0.0005"],
         expect="instruments.timing.time_tag_sigma_s", fresh=False),
    Case("max_loops_huge", sets=["pipeline.attitude.max_loops=10000000000"], expect="pipeline.attitude.max_loops",
         fresh=False),
    # --- --set paths through a scalar or a list
    Case("set_through_seed", sets=["seed.x.y=1"], expect="seed"),
    Case("set_through_name", sets=["name.x=1"], expect="name", fresh=False),
    Case("set_through_int", sets=["target.wall.count_along.x=1"], expect="target.wall.count_along", fresh=False),
    Case("set_through_list_item_field", sets=["target.boards.0.id.x=1"], expect="target.boards.0.id", fresh=False),
    Case("set_list_by_name", sets=["target.lights.x=1"], expect="target.lights", fresh=False),
    Case("set_unknown_field", sets=["lidar.scan.prf=1"], expect="lidar.scan.prf", fresh=False),
    Case("set_empty_path", sets=["=1"], fresh=False),
    Case("set_no_equals", sets=["lidar.scan.prf_hz"], fresh=False),
    Case("set_seed_5000_digits", sets=[f"seed={BIG_DIGITS}"], expect="seed", fresh=False),
    Case("set_wrong_type", sets=["target.wall.count_along=many"], expect="target.wall.count_along", fresh=False),
    Case("set_section_to_scalar", sets=["lidar=5"], expect="lidar", fresh=False),
    # --- files: YAML limits
    Case("duplicate_keys", text=SMALL_TEXT + "lidar:\n  noise: false\nlidar:\n  noise: true\n", expect="duplicate key"),
    Case("seed_sexagesimal", text=SMALL_TEXT.replace("seed: 1", "seed: 1:30"), expect="seed"),
    Case("non_utf8", text=SMALL_TEXT.encode() + "description: caf\u00e9\n".encode("latin-1"), expect="UTF-8"),
    Case("nesting_1000_flow", text="target: " + "[" * 1000 + "]" * 1000 + "\n", expect="nest"),
    Case("nesting_1000_block", text=_nested_block(1000), expect="nested"),
    Case("self_alias", text="target: &t\n  wall: *t\n", expect="alias"),
    Case("yaml_bomb_params", text=SMALL_TEXT + _bomb(), expect="alias"),
    Case("seed_5000_digits", text=SMALL_TEXT.replace("seed: 1", f"seed: {BIG_DIGITS}"), expect="digits"),
    Case("huge_file", text="description: " + "x" * (5 * 2**20) + "\n", expect="bytes", fresh=False),
    Case("top_level_list", text="- 1\n- 2\n", expect="mapping", fresh=False),
    Case("binary_garbage", text=bytes(range(256)) * 4, fresh=False),
    Case("python_tag", text="name: !!python/object/apply:os.system ['echo pwned']\n", expect="YAML", fresh=False),
    Case("bad_yaml", text="target:\n  wall: [1\n", expect="YAML", fresh=False),
    Case("tab_indent", text="target:\n\twall: {}\n", expect="YAML", fresh=False),
    Case("unknown_section", text=SMALL_TEXT + "sleds: {}\n", expect="sleds", fresh=False),
    Case("null_section", text=SMALL_TEXT + "lidar: ~\n", expect="lidar", fresh=False),
    Case("missing_file", scenario="/nonexistent/scenario.yaml", expect="neither a built-in", fresh=False),
    Case("directory", scenario="/", expect="neither a built-in", fresh=False),
    # --- `run`: refused before anything is written (the schema or the resource estimate)
    Case("run_inf_peak_power", "run", sets=["lidar.radiometry.peak_power_w=.inf"], expect="peak_power_w"),
    Case("run_nan_mounts", "run", sets=["sled.bench.lidar.position_m=[.nan, .nan, .nan]"], expect="sled.bench.lidar"),
    Case("run_tolerance_1e-6", "run", sets=["target.tessellation.tolerance_m=1e-6"],
         expect="target.tessellation.tolerance_m"),
    Case("run_burn_accel_1e-6", "run", sets=["sled.profile.burn_accel_m_s2=1e-6"], expect="burn_accel_m_s2"),
    Case("run_n_subrays_30301", "run", sets=["lidar.beam.n_subrays=30301"], expect="lidar.beam.n_subrays"),
    Case("run_pre_release_1e9", "run", sets=["sled.profile.pre_release_s=1e9"], expect="pre_release_s"),
    Case("run_bin_1e-6", "run", sets=["pipeline.hazards.bin_m=1e-6"], expect="pipeline.hazards.bin_m"),
    Case("run_bin_1mm", "run", sets=["pipeline.hazards.bin_m=0.001"], expect="pipeline.hazards.bin_m", fresh=False),
    Case("run_huge_calibration", "run", sets=["digicam.camera.width_px=8192", "digicam.camera.height_px=8192",
                                              "digicam.calibration.samples_axis=16"],
         expect="digicam.calibration.samples_axis", fresh=False),
    Case("run_huge_digicam_batch", "run", sets=["digicam.camera.width_px=8192", "digicam.camera.height_px=8192",
                                                "digicam.sampling.batch_frames=256"],
         expect="digicam.sampling.batch_frames", fresh=False),
    Case("run_bad_memory_limit", "run", env={"HDTSIM_MEMORY_LIMIT_GB": "lots"}, expect="HDTSIM_MEMORY_LIMIT_GB",
         fresh=False),
    Case("run_nan_memory_limit", "run", env={"HDTSIM_MEMORY_LIMIT_GB": "nan"}, expect="HDTSIM_MEMORY_LIMIT_GB",
         fresh=False),
    # --- campaign files (expanded and validated before any case runs)
    Case("campaign_too_many_cases", "campaign", text="base: small\nsweep:\n  axes:\n"
         "    - {path: lidar.beam.divergence_mrad, linspace: [1, 2, 100000]}\n"
         "    - {path: target.survey.point_sigma_m, linspace: [0.001, 0.002, 100000]}\n", expect="at most 100000",
         fresh=False),
    Case("campaign_logspace_overflow", "campaign", text="base: small\nsweep:\n  axes:\n"
         "    - {path: lidar.beam.divergence_mrad, logspace: [0, 400, 3]}\n", expect="logspace", fresh=False),
    Case("campaign_nan_override", "campaign", text="base: small\noverrides:\n  lidar.scan.prf_hz: .nan\n",
         expect="prf_hz", fresh=False),
    Case("campaign_bomb", "campaign", text="base: small\n" + _bomb().replace("pipeline:", "overrides:"),
         expect="alias", fresh=False),
    Case("run_duplicate_keys", "run", text=SMALL_TEXT + "seed: 2\n", expect="duplicate key", fresh=False),
]


@dataclass
class Result:
    rc: int | None
    stdout: str
    stderr: str
    out_exists: bool
    timed_out: bool


def _prepare(case: Case, root: Path) -> tuple[list[str], dict[str, str], Path, Path]:
    """The command line (after `hdtsim`), the environment, the case's folder and its --out path."""
    d = root / case.id
    d.mkdir()
    scenario = case.scenario or "small"
    if case.text is not None:
        p = d / "scenario.yaml"
        p.write_bytes(case.text if isinstance(case.text, bytes) else case.text.encode("utf-8"))
        scenario = str(p)
    out = d / "out"
    args = [case.command, scenario]
    if case.command == "run":
        args += ["--out", str(out), "--quiet"]
    elif case.command == "campaign":
        args += ["--out", str(out), "--dry-run", "--quiet"]
    for s in case.sets:
        args += ["--set", s]
    args += case.extra
    env = {"HDTSIM_CACHE": str(root / "cache"), "HDTSIM_MEMORY_LIMIT_GB": "8", **case.env}
    return args, env, d, out


def _run_fresh(case: Case, root: Path) -> Result:
    args, env, d, out = _prepare(case, root)
    try:
        res = subprocess.run([sys.executable, "-m", "hdtsim", *args], capture_output=True, text=True, errors="replace",
                             timeout=CASE_TIMEOUT_S, env={**os.environ, **env}, cwd=d)
        return Result(res.returncode, res.stdout, res.stderr, out.exists(), False)
    except subprocess.TimeoutExpired as exc:
        return Result(None, str(exc.stdout or ""), str(exc.stderr or ""), out.exists(), True)


def _driver(cases_json: str, results_json: str) -> None:
    """Run cases through hdtsim.campaign.cli.main in this process (argv and environment patched,
    stdout/stderr captured), each under a SIGALRM timeout; results as JSON."""
    import json

    from hdtsim.campaign.cli_probe import run_cli

    results = {}
    for c in json.loads(Path(cases_json).read_text()):
        saved = dict(os.environ)
        os.environ.update(c["env"])
        try:
            r = run_cli(c["args"], CASE_TIMEOUT_S)
        finally:
            os.environ.clear()
            os.environ.update(saved)
        results[c["id"]] = {"rc": r.rc, "stdout": r.stdout[-20000:], "stderr": r.stderr[-20000:],
                            "out_exists": Path(c["out"]).exists(), "timed_out": r.hung}
    Path(results_json).write_text(json.dumps(results))


def _run_driven(cases: list[Case], root: Path) -> dict[str, Result]:
    import json

    todo = []
    for c in cases:
        args, env, d, out = _prepare(c, root)
        todo.append({"id": c.id, "args": args, "env": env, "out": str(out)})
    cj, rj = root / "driven_cases.json", root / "driven_results.json"
    cj.write_text(json.dumps(todo))
    proc = subprocess.run([sys.executable, __file__, "--driver", str(cj), str(rj)], capture_output=True, text=True,
                          timeout=CASE_TIMEOUT_S * 3, cwd=root)
    if not rj.exists():  # the driver itself died (a crash in native code): every case fails with its output
        return {c.id: Result(proc.returncode, proc.stdout, proc.stderr, False, False) for c in cases}
    return {k: Result(**v) for k, v in json.loads(rj.read_text()).items()}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, Result]:
    root = tmp_path_factory.mktemp("hostile")
    with ThreadPoolExecutor(max_workers=3) as pool:
        driven = pool.submit(_run_driven, [c for c in CASES if not c.fresh], root)
        futures = {c.id: pool.submit(_run_fresh, c, root) for c in CASES if c.fresh}
        results = {k: f.result() for k, f in futures.items()}
        results.update(driven.result())
    return results


def test_case_ids_unique():
    assert len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile_input_is_one_clean_error(case: Case, corpus):
    r = corpus[case.id]
    assert not r.timed_out, f"hang: no answer within {CASE_TIMEOUT_S} s"
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr[-3000:]
    assert r.rc == 2, (r.rc, r.stderr[-3000:])
    lines = r.stderr.splitlines()
    assert lines and lines[0].startswith("error: "), r.stderr[:2000]
    assert sum(ln.startswith("error:") for ln in lines) == 1, r.stderr[:2000]
    assert "internal error" not in r.stderr
    if case.expect:
        assert case.expect in r.stderr, r.stderr[:2000]
    if case.command == "run":
        assert not r.out_exists, "the run directory was created before the refusal"


# ------------------------------------------------------------------------------------- the schema
def _bounds(meta) -> tuple[object, object]:
    import annotated_types as at
    from pydantic.fields import FieldInfo

    lo = hi = None
    for m in meta:
        if isinstance(m, FieldInfo):
            l2, h2 = _bounds(m.metadata)
            lo, hi = (lo if l2 is None else l2), (hi if h2 is None else h2)
        elif isinstance(m, at.Ge):
            lo = m.ge
        elif isinstance(m, at.Gt):
            lo = m.gt
        elif isinstance(m, at.Le):
            hi = m.le
        elif isinstance(m, at.Lt):
            hi = m.lt
    return lo, hi


def _has_max_len(meta) -> bool:
    import annotated_types as at
    from pydantic.fields import FieldInfo

    return any(isinstance(m, at.MaxLen) or (isinstance(m, FieldInfo) and _has_max_len(m.metadata)) for m in meta)


def unbounded_fields(model) -> list[str]:
    """Every int/float leaf of `model` without both a lower and an upper bound, and every str, list,
    dict or variadic tuple without a maximum length (free-form `Any` values are checked by their model)."""
    import types

    from pydantic import BaseModel

    seen: set[type] = set()
    out: list[str] = []

    def walk(tp, meta, path):
        origin = typing.get_origin(tp)
        if origin is typing.Annotated:
            base, *extra = typing.get_args(tp)
            return walk(base, list(meta) + list(extra), path)
        if origin is typing.Union or isinstance(tp, types.UnionType):
            for a in typing.get_args(tp):
                if a is not type(None):
                    walk(a, meta, path)
            return
        if origin is typing.Literal or tp in (bool, type(None)) or tp is typing.Any:
            return
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            if tp not in seen:
                seen.add(tp)
                for name, f in tp.model_fields.items():
                    walk(f.annotation, list(f.metadata), f"{path}.{name}" if path else name)
            return
        if tp in (int, float):
            lo, hi = _bounds(meta)
            if lo is None or hi is None:
                out.append(f"{path}: {tp.__name__} bounded {lo}..{hi}")
            return
        if tp is str:
            if not _has_max_len(meta):
                out.append(f"{path}: str without max_length")
            return
        if origin in (list, tuple, dict):
            args = typing.get_args(tp)
            variadic = origin in (list, dict) or Ellipsis in args
            if variadic and not _has_max_len(meta):
                out.append(f"{path}: {origin.__name__} without max_length")
            if origin is dict:
                walk(args[0], [], path + ".<key>")
                walk(args[1], [], path + ".*")
            else:
                for i, a in enumerate(a for a in args if a is not Ellipsis):
                    walk(a, [], f"{path}.{'*' if variadic else i}")
            return
        out.append(f"{path}: unhandled type {tp!r}")

    walk(model, [], "")
    return out


def test_every_count_size_and_rate_is_bounded_in_the_schema():
    from hdtsim.campaign.campaign_config import CampaignConfig
    from hdtsim.campaign.scenario import Scenario

    missing = unbounded_fields(Scenario) + [f"campaign: {p}" for p in unbounded_fields(CampaignConfig)]
    assert not missing, "fields without physical bounds:\n" + "\n".join(missing)


def test_bounds_appear_in_the_json_schema():
    from hdtsim.campaign.scenario import Scenario

    s = Scenario.model_json_schema()
    prf = s["$defs"]["ScanConfig"]["properties"]["prf_hz"]
    assert prf["exclusiveMinimum"] == 0.5 and prf["maximum"] == 1e6


# ------------------------------------------------------------------------------ resource estimate
def test_resource_estimate_refuses_naming_the_field():
    from hdtsim.campaign.resources import check, estimate
    from hdtsim.campaign.scenario import load_scenario
    from hdtsim.core.config import ConfigError

    sc = load_scenario("small")
    est = check(sc, limit_bytes=8 * 2**30)  # the built-in fits comfortably
    assert {e.stage for e in est} >= {"target", "simulate", "scan", "digicam", "process"}
    # a batch is cut to lidar.max_subrays_per_batch sub-rays: with the default budget a 9919-sub-ray beam fits
    check(load_scenario("small", ["lidar.beam.n_subrays=9919"]), ["scan"], limit_bytes=8 * 2**30)
    for sets, fld in [(["lidar.beam.n_subrays=9919", "lidar.max_subrays_per_batch=1073741824"],
                       "lidar.beam.n_subrays"),  # 20 000 pulses a batch (whole frames) x 9919: 18.5 GiB
                      (["target.tessellation.tolerance_m=1e-6"], "target.tessellation.tolerance_m"),
                      (["pipeline.hazards.bin_m=0.001"], "pipeline.hazards.bin_m"),
                      (["digicam.calibration.samples_axis=16", "digicam.camera.width_px=8192",
                        "digicam.camera.height_px=8192"], "digicam.calibration.samples_axis"),
                      # 100 views' radiance held at once: 100 x 8192^2 x 8 B = 50 GiB
                      (["digicam.calibration.n_views=100", "digicam.calibration.samples_axis=1",
                        "digicam.camera.width_px=8192", "digicam.camera.height_px=8192"],
                       "digicam.calibration.n_views")]:
        with pytest.raises(ConfigError) as ei:
            check(load_scenario("small", sets), limit_bytes=8 * 2**30)
        assert fld in [p for p, _ in ei.value.errors], ei.value.errors
        assert "GiB" in str(ei.value) and "HDTSIM_MEMORY_LIMIT_GB" in str(ei.value)
    # stages not run are not estimated: a huge map does not stop a scan
    big_map = load_scenario("small", ["pipeline.hazards.bin_m=0.001"])
    check(big_map, ["scan"], limit_bytes=8 * 2**30)
    assert all(e.bytes >= 0 for e in estimate(big_map))


def test_memory_limit_from_the_environment(monkeypatch):
    from hdtsim.campaign.resources import memory_limit_bytes
    from hdtsim.core.config import ConfigError

    monkeypatch.setenv("HDTSIM_MEMORY_LIMIT_GB", "2.5")
    assert memory_limit_bytes() == (2.5 * 2**30, "HDTSIM_MEMORY_LIMIT_GB")
    for bad in ("0", "-1", "inf", "nan", "x"):
        monkeypatch.setenv("HDTSIM_MEMORY_LIMIT_GB", bad)
        with pytest.raises(ConfigError, match="HDTSIM_MEMORY_LIMIT_GB"):
            memory_limit_bytes()


# ------------------------------------------------------------------------------------ YAML limits
@pytest.mark.parametrize("parser", ["libyaml", "python"])
def test_yaml_limits_in_process(parser, monkeypatch):
    from hdtsim.core import yamlio
    from hdtsim.core.yamlio import YamlError, load_yaml

    if parser == "python":
        monkeypatch.setattr(yamlio, "_CLoader", None)
    elif yamlio._CLoader is None:
        pytest.skip("PyYAML without libyaml")
    monkeypatch.setattr(yamlio, "MAX_NODES", 20_000)  # hdt1b has about 7 000; a small limit keeps this fast

    assert load_yaml("seed: 1:30")["seed"] == "1:30"  # YAML 1.2: no base 60
    assert load_yaml("a: yes\nb: 0o17\nc: 0x1f\nd: 1_000") == {"a": "yes", "b": 15, "c": 31, "d": "1_000"}
    assert load_yaml("a: &x [1, 2]\nb: *x") == {"a": [1, 2], "b": [1, 2]}  # ordinary aliases still work
    for text, msg in [("a: 1\na: 2", "duplicate key"), ("a: &x [*x]", "self-referencing"),
                      ("[" * 100 + "]" * 100, "nested"), (_bomb(), "alias"), (f"a: {BIG_DIGITS}", "digits"),
                      (b"a: \xff", "UTF-8"), ("? [1]\n: 2", "scalar"), ("a: [1\n", "not valid YAML"),
                      ("a: !!python/object/apply:os.system [ls]", "not valid YAML"),
                      ("a: [" + ",".join(["0"] * (yamlio.MAX_NODES + 1)) + "]", "nodes")]:
        with pytest.raises(YamlError, match=msg):
            load_yaml(text, "f.yaml")
    # the two parsers read a scenario alike
    text = (resources.files("hdtsim.campaign") / "scenarios" / "hdt1b.yaml").read_text()
    import yaml

    assert load_yaml(text) == yaml.safe_load(text)


def test_plugin_params_must_be_finite_and_bounded():
    from pydantic import ValidationError

    from hdtsim.pipeline.config import PipelineConfig

    assert PipelineConfig(hazards={"params": {"factor": 3.0, "k": [1, "a", {"b": None}]}})
    for params in ({"f": float("inf")}, {"f": [1.0, float("nan")]}, {"f": 10**30}, {"f": object()},
                   {"f": "x" * 20000}):
        with pytest.raises(ValidationError):
            PipelineConfig(hazards={"params": params})


if __name__ == "__main__" and len(sys.argv) == 4 and sys.argv[1] == "--driver":
    _driver(sys.argv[2], sys.argv[3])
