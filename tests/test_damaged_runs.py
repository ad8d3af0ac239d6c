"""Damaged run directories give clean errors (issue 17): a corpus of damaged copies of one real `small`
run (missing, truncated, corrupt, zero-byte and non-JSON files, manifests of the wrong shape, missing
truth/, junk, read-only folders, link loops, a fifo, unrecorded or changed products, a staging
directory left by a killed command) driven through `hdtsim process` and `hdtsim validate` as
subprocesses: never a traceback nor the internal-error exit (70); exit 0 having said what it skipped,
or exit 2 with one `error:` line naming the file and the stage that writes it; nothing written
outside the run directory."""
from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import pytest

ROOT = Path(__file__).resolve().parent.parent
STAGES = ("target", "simulate", "scan", "digicam", "process", "validate")
FAST = ["digicam.sequence.max_frames=60", "digicam.calibration.n_views=6"]


# ------------------------------------------------------------------------------------- damage
def _rm(rel):
    def f(r: Path):
        p = r / rel
        shutil.rmtree(p) if p.is_dir() else p.unlink()
    return f


def _truncate(rel, keep=0.5):
    def f(r: Path):
        p = r / rel
        data = p.read_bytes()
        p.write_bytes(data[:int(len(data) * keep)])
    return f


def _corrupt(rel):
    def f(r: Path):
        p = r / rel
        data = bytearray(p.read_bytes())
        mid = len(data) // 2
        data[mid:mid + 64] = bytes((b ^ 0x5A) for b in data[mid:mid + 64])
        p.write_bytes(bytes(data))
    return f


def _write(rel, text):
    def f(r: Path):
        p = r / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.is_dir():
            shutil.rmtree(p)
        p.write_text(text)
    return f


def _manifest(edit: Callable[[dict], object]):
    def f(r: Path):
        m = json.loads((r / "manifest.json").read_text())
        (r / "manifest.json").write_text(json.dumps(edit(m)))
    return f


def _set(key, value):
    def edit(m):
        m[key] = value
        return m
    return edit


def _both(*fs):
    def f(r: Path):
        for g in fs:
            g(r)
    return f


def _junk(r: Path):
    (r / "notes.txt").write_text("a user's notes\n")
    (r / "sensors" / "junk.bin").write_bytes(os.urandom(1000))
    (r / "products" / "README").write_text("x")
    (r / "truth" / "extra").mkdir()
    (r / ".hidden").write_text("x")


def _readonly(rel):
    def f(r: Path):
        p = r / rel
        for q in [p, *p.rglob("*")]:
            q.chmod(stat.S_IMODE(q.stat().st_mode) & ~0o222)
    return f


def _loops(r: Path):
    os.symlink("loop", r / "sensors" / "loop")                  # a link to itself
    (r / "sensors" / "d").mkdir()
    os.symlink("..", r / "sensors" / "d" / "up")                # a directory loop
    os.symlink("../../outside.txt", r / "products" / "outside")  # a link out of the run


def _fifo(r: Path):
    os.mkfifo(r / "sensors" / "pipe")


def _marker(r: Path):
    (r / ".hdtsim-partial.json").write_text(json.dumps({"pid": 999999999, "command": "hdtsim run small"}))


def _unrecorded_product(r: Path):
    shutil.copy(r / "products" / "points_flight_truth.parquet", r / "products" / "points_flight.parquet")


def _swap_digicam_png(r: Path):
    a, b = r / "sensors/digicam/000010.png", r / "sensors/digicam/000011.png"
    da, db = a.read_bytes(), b.read_bytes()
    a.write_bytes(db)
    b.write_bytes(da)


NOMAN = _rm("manifest.json")
M = "manifest.json"
P, V = None, None  # no error expected

# name -> (damage, (exit of process, the file its error names), (exit of validate, the file its error names)).
# validate refuses a run whose sensors are no longer those its products were made from (stale products).
CORPUS: dict[str, tuple[Callable[[Path], None], tuple[int, str | None], tuple[int, str | None]]] = {
    "missing_imu": (_rm("sensors/imu.parquet"), (0, P), (2, "sensors/imu.parquet")),
    "missing_ldm": (_rm("sensors/ldm.parquet"), (0, P), (2, "sensors/ldm.parquet")),
    "missing_lidar": (_rm("sensors/lidar.parquet"), (0, P), (2, "sensors/lidar.parquet")),
    "missing_digicam": (_rm("sensors/digicam"), (0, P), (2, "sensors/digicam/")),
    "missing_survey": (_rm("sensors/survey.csv"), (0, P), (2, "sensors/survey.csv")),
    "missing_sled_survey": (_rm("sensors/sled_survey.json"), (0, P), (2, "sensors/sled_survey.json")),
    "missing_alignment": (_rm("sensors/alignment.json"), (0, P), (2, "sensors/alignment.json")),
    "missing_timing": (_rm("sensors/timing.json"), (0, P), (2, "sensors/timing.json")),
    "missing_frame": (_rm("sensors/digicam/000010.png"), (0, P), (2, "sensors/digicam/000010.png")),
    "truncated_imu": (_truncate("sensors/imu.parquet"), (2, "sensors/imu.parquet"), (2, "sensors/imu.parquet")),
    "corrupt_lidar": (_corrupt("sensors/lidar.parquet"), (2, "sensors/lidar.parquet"), (2, "sensors/lidar.parquet")),
    "zero_ldm": (_truncate("sensors/ldm.parquet", 0), (2, "sensors/ldm.parquet"), (2, "sensors/ldm.parquet")),
    "zero_frames_table": (_truncate("sensors/digicam/frames.parquet", 0), (2, "sensors/digicam/frames.parquet"), (2, "sensors/digicam/frames.parquet")),
    "nonjson_timing": (_write("sensors/timing.json", "{ not json"), (2, "sensors/timing.json"), (2, "sensors/timing.json")),
    "nonjson_alignment": (_write("sensors/alignment.json", "\xff\xfe garbage"), (2, "sensors/alignment.json"), (2, "sensors/alignment.json")),
    "wrong_form_sled_survey": (_write("sensors/sled_survey.json", "{}"), (2, "sensors/sled_survey.json"), (2, "sensors/sled_survey.json")),
    "deep_json_timing": (_write("sensors/timing.json", "[" * 100000 + "]" * 100000), (2, "sensors/timing.json"),
                         (2, "sensors/timing.json")),
    "corrupt_png": (_corrupt("sensors/digicam/000020.png"), (2, "sensors/digicam/000020.png"), (2, "sensors/digicam/000020.png")),
    "swapped_pngs": (_swap_digicam_png, (2, "sensors/digicam/000010.png"), (2, "sensors/digicam/000010.png")),
    "manifest_list": (_write(M, "[1, 2, 3]"), (2, M), (2, M)),
    "manifest_wrong_types": (_manifest(_set("seed", "seven")), (2, M), (2, M)),
    "manifest_files_not_table": (_manifest(_set("files", ["a", "b"])), (2, M), (2, M)),
    "manifest_stage_io_bad": (_manifest(_set("stage_io", {"process": 3})), (2, M), (2, M)),
    "manifest_nonjson": (_write(M, '{"seed": 1,'), (2, M), (2, M)),
    "manifest_zero": (_write(M, ""), (2, M), (2, M)),
    "manifest_is_dir": (_both(NOMAN, lambda r: (r / M).mkdir()), (0, P), (2, M)),
    "manifest_missing": (NOMAN, (0, P), (2, M)),
    "manifest_hash_edited": (_manifest(lambda m: {**m, "files": {**m["files"], "sensors/imu.parquet": "0" * 64}}),
                             (2, "sensors/imu.parquet"), (0, V)),
    "missing_truth": (_rm("truth"), (0, P), (2, "truth/target.json")),
    "missing_trajectory_truth": (_rm("truth/trajectory.parquet"), (0, P), (2, "truth/trajectory.parquet")),
    "truth_is_file": (_both(_rm("truth"), _write("truth", "not a folder")), (0, P), (2, "truth/target.json")),
    "missing_sensors": (_rm("sensors"), (2, "sensors"), (2, "sensors/lidar.parquet")),
    "sensors_is_file": (_both(_rm("sensors"), _write("sensors", "x")), (2, "sensors"), (2, "sensors/lidar.parquet")),
    "product_changed": (_write("products/site_truth_truth.json", "{}"), (0, P), (2, "products/site_truth_truth.json")),
    "product_removed": (_rm("products/maps_truth_truth.npz"), (0, P), (2, "products/maps_truth_truth.npz")),
    "product_unrecorded": (_unrecorded_product, (0, P), (2, "products/points_flight.parquet")),
    "validation_is_file": (_both(_rm("validation"), _write("validation", "x")), (0, P), (0, V)),
    "junk_files": (_junk, (0, P), (0, V)),
    "readonly_products": (_readonly("products"), (0, P), (0, V)),
    "readonly_run": (_readonly(""), (0, P), (0, V)),
    "symlink_loops": (_loops, (0, P), (0, V)),
    "fifo_in_sensors": (_fifo, (0, P), (0, V)),
    "staging_marker": (_marker, (2, "hdtsim command"), (2, "hdtsim command")),
    "nomanifest_truncated_imu": (_both(NOMAN, _truncate("sensors/imu.parquet")), (2, "sensors/imu.parquet"), (2, M)),
    "nomanifest_nonjson_timing": (_both(NOMAN, _write("sensors/timing.json", "nope")), (2, "sensors/timing.json"),
                                  (2, M)),
    "nomanifest_deep_timing": (_both(NOMAN, _write("sensors/timing.json", "[" * 100000)), (2, "sensors/timing.json"),
                               (2, M)),
    "nomanifest_corrupt_png": (_both(NOMAN, _write("sensors/digicam/000030.png", "not a png")),
                               (2, "sensors/digicam/000030.png"), (2, M)),
    "nomanifest_bad_survey": (_both(NOMAN, _write("sensors/survey.csv", "a,b\n1,2\n")), (2, "sensors/survey.csv"),
                              (2, M)),
    "nomanifest_zero_lidar": (_both(NOMAN, _truncate("sensors/lidar.parquet", 0)), (2, "sensors/lidar.parquet"),
                              (2, M)),
}


def _producer(rel: str) -> str | None:
    """The stage an error about `rel` must name (None: a file no single stage writes)."""
    for prefix, stage in (("sensors/digicam/", "digicam"), ("sensors/lidar", "scan"), ("sensors/survey", "target"),
                          ("sensors/", "simulate"), ("truth/target", "target"), ("truth/", "simulate"),
                          ("products/", "process")):
        if rel.startswith(prefix) and rel != "sensors":
            return stage
    return None


def _env(tmp: Path) -> dict[str, str]:
    env = dict(os.environ, HDTSIM_CACHE=os.environ.get("HDTSIM_CACHE") or str(tmp / "cache"))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("damaged_base")
    out = tmp / "base"
    r = subprocess.run([sys.executable, "-m", "hdtsim", "run", "small", "--quiet", "--out", str(out),
                        *[a for s in FAST for a in ("--set", s)]], cwd=ROOT, env=_env(tmp), capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return out


def _snapshot(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _hdtsim(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hdtsim", *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)


def _check(name: str, command: str, r: subprocess.CompletedProcess, want: int, names: str | None) -> list[str]:
    bad = []
    where = f"{name}/{command}"
    if "Traceback" in r.stderr or "Traceback" in r.stdout:
        bad.append(f"{where}: traceback:\n{r.stderr[-2000:]}")
    if r.returncode != want:
        bad.append(f"{where}: exit {r.returncode}, expected {want}:\n{r.stdout[-800:]}\n{r.stderr[-1500:]}")
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    if r.returncode == 2:
        others = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith(("error:", "note:"))]
        if len(errors) != 1 or others:
            bad.append(f"{where}: not one error line: {r.stderr[-1500:]}")
        elif names is not None and names not in errors[0]:
            bad.append(f"{where}: the error does not name {names}: {errors[0]}")
        elif names is not None and _producer(names) and f"stage {_producer(names)}" not in errors[0]:
            bad.append(f"{where}: the error does not name the stage {_producer(names)}: {errors[0]}")
    return bad


def _one_case(name: str, base: Path, work: Path, env: dict[str, str]) -> list[str]:
    damage, on_process, on_validate = CORPUS[name]
    problems = []
    for command, (want, names) in (("process", on_process), ("validate", on_validate)):
        parent = work / name / command
        parent.mkdir(parents=True)
        (parent / "outside.txt").write_text("outside the run\n")
        run = parent / "run"
        shutil.copytree(base, run, symlinks=True)
        damage(run)
        before = _snapshot(parent)
        r = _hdtsim([command, str(run)], env)
        problems += _check(name, command, r, want, names)
        if _snapshot(parent) != before:
            problems.append(f"{name}/{command}: wrote beside the run: {sorted(set(_snapshot(parent)) - set(before))}")
        if (parent / "outside.txt").read_text() != "outside the run\n":
            problems.append(f"{name}/{command}: changed a file outside the run through a link")
        if command == "process" and r.returncode == 0 and name.startswith("missing_") and name not in (
                "missing_truth", "missing_trajectory_truth"):
            if "skipped" not in r.stdout:
                problems.append(f"{name}/process: did not say what it skipped:\n{r.stdout[-800:]}")
        for p in (run, *[q for q in run.rglob("*") if q.is_dir() and not q.is_symlink()]):
            try:
                p.chmod(stat.S_IMODE(p.stat().st_mode) | 0o700)
            except OSError:
                pass
    return problems


def test_corpus_is_large_enough():
    assert len(CORPUS) >= 29


@pytest.mark.slow
def test_damaged_runs_give_clean_errors(base_run, tmp_path):
    env = _env(tmp_path)
    crash = Path(env["HDTSIM_CACHE"]) / "crash"
    crashes_before = set(crash.glob("*")) if crash.exists() else set()
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(lambda n: _one_case(n, base_run, tmp_path / "cases", env), CORPUS))
    problems = [p for ps in results for p in ps]
    crashes = (set(crash.glob("*")) if crash.exists() else set()) - crashes_before
    assert not crashes, f"crash reports written: {sorted(map(str, crashes))}"
    assert not problems, "\n\n".join(problems)


@pytest.mark.slow
def test_process_after_a_removed_input_leaves_no_old_product(base_run, tmp_path):
    """A removed input: process drops what depended on it (no old product stays) and the grading of
    the old products goes with them; validate then grades what is there."""
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    (run / "sensors" / "lidar.parquet").unlink()
    env = _env(tmp_path)
    r = _hdtsim(["process", str(run)], env)
    assert r.returncode == 0, r.stderr
    assert "skipped points_truth_truth" in r.stdout
    assert not list((run / "products").glob("points_*")) and not list((run / "products").glob("maps_*"))
    m = json.loads((run / "manifest.json").read_text())
    assert "validate" not in m["stage_io"] and not (run / "validation" / "metrics.json").exists()
    assert set(m["files"]) == {p.relative_to(run).as_posix() for p in run.rglob("*")
                               if p.is_file() and p.name != "manifest.json" and not p.name.startswith(".")}
    assert re.search(r"stage validate is out of date", r.stderr)
