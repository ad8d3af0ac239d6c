"""Run directories that cannot lie (issue 17): staging + one rename, the per-run lock, refusal of a
reused --out, input hashes per stage, stale products never graded, plug-ins only by the user's hand."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hdtsim.core.rundir import (PARTIAL_MARKER, RunDir, RunDirError, RunLocked, StagedRun, match_path, staging_path,
                                write_json_atomic, write_text_atomic)

ROOT = Path(__file__).resolve().parent.parent


def _cli(args, **kw):
    from hdtsim.campaign.cli import app

    return CliRunner().invoke(app, [str(a) for a in args], **kw)


def _error_lines(r) -> list[str]:
    return [ln for ln in r.output.splitlines() if ln.startswith("error:")]


# ------------------------------------------------------------------------------------- core: StagedRun
def test_staged_run_commits_by_one_rename_and_aborts_without_trace(tmp_path):
    out = tmp_path / "run"
    with StagedRun(out, command="test") as st:
        assert st.staging == staging_path(out.absolute()) and st.staging.is_dir()
        assert (st.staging / PARTIAL_MARKER).exists() and not out.exists()
        write_text_atomic(st.run.root / "sensors" / "a.txt", "a")
        st.run.write_manifest(config={}, seed=1, stage="t", timings_s={}, previous={})
        st.commit()
    assert (out / "sensors" / "a.txt").read_text() == "a" and RunDir(out).is_complete()
    assert not st.staging.exists() and not (out / PARTIAL_MARKER).exists()
    with pytest.raises(ZeroDivisionError):
        with StagedRun(out, command="test", clone=True) as st:
            write_text_atomic(st.run.root / "sensors" / "a.txt", "changed")
            1 / 0
    assert (out / "sensors" / "a.txt").read_text() == "a" and not st.staging.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_clone_is_hard_links_and_the_original_never_changes(tmp_path):
    out = tmp_path / "run"
    with StagedRun(out) as st:
        write_text_atomic(st.run.root / "sensors" / "a.txt", "old")
        write_text_atomic(st.run.root / "products" / "p.txt", "product")
        st.run.write_manifest(config={}, seed=1, stage="t", timings_s={}, previous={})
        st.commit()
    ino = (out / "sensors" / "a.txt").stat().st_ino
    with StagedRun(out, clone=True, drop=lambda rel: match_path(rel, "products/**")) as st:
        assert (st.staging / "sensors" / "a.txt").stat().st_ino == ino  # a link, not a copy
        assert not (st.staging / "products" / "p.txt").exists() and not (st.staging / "manifest.json").exists()
        write_text_atomic(st.run.root / "sensors" / "a.txt", "new")  # replaced by rename: the original keeps "old"
        assert (out / "sensors" / "a.txt").read_text() == "old"
        st.commit()
    assert (out / "sensors" / "a.txt").read_text() == "new" and not (out / "products" / "p.txt").exists()


def test_a_second_writer_is_refused_and_a_dead_ones_staging_taken_over(tmp_path):
    out = tmp_path / "run"
    with StagedRun(out, command="first"):
        with pytest.raises(RunLocked, match="another hdtsim command .*first"):
            with StagedRun(out, command="second"):
                pass
    # a writer killed with SIGKILL: its staging directory stays, visibly incomplete; the next takes it over
    code = textwrap.dedent(f"""
        import time
        from hdtsim.core.rundir import StagedRun
        st = StagedRun({str(out)!r}, command="doomed").__enter__()
        (st.staging / "sensors").mkdir()
        (st.staging / "sensors" / "half.bin").write_bytes(b"x" * 100)
        print("ready", flush=True)
        time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    with pytest.raises(RunLocked, match=f"pid {p.pid}"):
        with StagedRun(out):
            pass
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    staging = staging_path(out.absolute())
    assert staging.is_dir() and not out.exists()
    assert json.loads((staging / PARTIAL_MARKER).read_text())["pid"] == p.pid
    with StagedRun(out, command="next") as st:
        assert st.took_over["pid"] == p.pid and not (st.staging / "sensors").exists()
        st.run.write_manifest(config={}, seed=1, stage="t", timings_s={}, previous={})
        st.commit()
    assert RunDir(out).is_complete() and not staging.exists()


@pytest.mark.parametrize("text,why", [("[1, 2]", "a JSON list"), ('{"seed": "x", "stages": [], "config": {}, '
                                                                   '"files": {}}', "'seed' is a str"),
                                      ("{", "not a JSON manifest"), ("", "not a JSON manifest"),
                                      ('{"seed": 1, "stages": [], "config": {}}', "no 'files'")])
def test_a_damaged_manifest_is_a_clean_error(tmp_path, text, why):
    (tmp_path / "manifest.json").write_text(text)
    with pytest.raises(RunDirError, match=why):
        RunDir(tmp_path).read_manifest()


def test_file_hashes_survive_link_loops_and_fifos(tmp_path):
    (tmp_path / "sensors").mkdir()
    (tmp_path / "sensors" / "a.txt").write_text("a")
    os.symlink("loop", tmp_path / "sensors" / "loop")
    os.symlink("..", tmp_path / "sensors" / "up")
    os.mkfifo(tmp_path / "sensors" / "fifo")
    assert list(RunDir(tmp_path).file_hashes()) == ["sensors/a.txt"]


# ------------------------------------------------------------------------------------- the CLI on a reused --out
@pytest.fixture(scope="module")
def target_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reuse") / "run"
    r = _cli(["target", "small", "--out", out])
    assert r.exit_code == 0, r.output
    return out


def test_another_seed_or_config_is_refused_unless_overwrite(target_run, tmp_path):
    before = json.loads((target_run / "manifest.json").read_text())
    for args in (["--seed", "8"], ["--set", "target.survey.point_sigma_m=0.02"]):
        r = _cli(["simulate", "small", "--out", target_run, *args])
        assert r.exit_code == 2 and len(_error_lines(r)) == 1, r.output
        assert "--overwrite" in r.output and ("seed" in r.output or "target.survey.point_sigma_m" in r.output)
    assert json.loads((target_run / "manifest.json").read_text()) == before
    assert not staging_path(target_run).exists()
    # a directory with other things in it
    other = tmp_path / "other"
    other.mkdir()
    (other / "thesis.tex").write_text("x")
    r = _cli(["target", "small", "--out", other])
    assert r.exit_code == 2 and "no manifest.json" in r.output and (other / "thesis.tex").exists()
    r = _cli(["target", "small", "--out", other, "--overwrite"])
    assert r.exit_code == 0 and not (other / "thesis.tex").exists() and RunDir(other).is_complete()


def test_the_same_configuration_is_completed_stage_by_stage(target_run):
    r = _cli(["simulate", "small", "--out", target_run])
    assert r.exit_code == 0, r.output
    m = json.loads((target_run / "manifest.json").read_text())
    assert m["stages"] == ["target", "simulate"] and m["hdtsim_manifest_version"] == 2
    sim = m["stage_io"]["simulate"]
    assert "truth/target.json" in sim["inputs"] and "sensors/imu.parquet" in sim["outputs"]
    assert all(len(h) == 64 for h in sim["inputs"].values())
    on_disk = {p.relative_to(target_run).as_posix() for p in target_run.rglob("*") if p.is_file()} - {"manifest.json"}
    assert set(m["files"]) == on_disk


def test_a_second_concurrent_run_is_refused(target_run):
    with StagedRun(target_run, command="someone else"):
        r = _cli(["simulate", "small", "--out", target_run])
    assert r.exit_code == 2 and "another hdtsim command" in r.output and "someone else" in r.output


def test_fewer_frames_leave_no_old_png(tmp_path):
    out = tmp_path / "cam"
    small = ["--set", "digicam.sequence.max_frames=12", "--set", "digicam.calibration.n_views=3"]
    assert _cli(["digicam", "small", "--out", out, *small]).exit_code == 0
    fewer = ["--set", "digicam.sequence.max_frames=5", "--set", "digicam.calibration.n_views=3"]
    r = _cli(["digicam", "small", "--out", out, *fewer])
    assert r.exit_code == 2 and "digicam.sequence.max_frames" in r.output
    r = _cli(["digicam", "small", "--out", out, *fewer, "--overwrite"])
    assert r.exit_code == 0, r.output
    pngs = sorted(p.name for p in (out / "sensors" / "digicam").glob("*.png"))
    listed = sorted(Path(k).name for k in json.loads((out / "manifest.json").read_text())["files"]
                    if k.startswith("sensors/digicam/") and k.count("/") == 2 and k.endswith(".png"))
    assert pngs == listed and len(pngs) == 5


# ------------------------------------------------------------------------------------- process, validate
@pytest.fixture(scope="module")
def processed_run(tmp_path_factory):
    """target + simulate + process + validate of `small` (no LIDAR, no digicam): fast."""
    out = tmp_path_factory.mktemp("proc") / "run"
    r = _cli(["run", "small", "--out", out, "--quiet", "--stages", "simulate,process,validate"])
    assert r.exit_code == 0, r.output
    return out


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst, symlinks=True)
    return dst


def test_validate_refuses_products_made_from_other_inputs(processed_run, tmp_path):
    run = _copy(processed_run, tmp_path / "run")
    other = tmp_path / "other"
    assert _cli(["run", "small", "--out", other, "--quiet", "--seed", "8", "--stages", "simulate,process"]).exit_code == 0
    # a product from another run dropped in
    (run / "products" / "traj_flight.parquet").write_bytes((other / "products" / "traj_flight.parquet").read_bytes())
    r = _cli(["validate", run])
    assert r.exit_code == 2 and "products/traj_flight.parquet" in r.output and "stage process" in r.output
    # the sensors replaced (the manifest edited to match): the products are not what they came from
    run = _copy(processed_run, tmp_path / "run2")
    (run / "sensors" / "imu.parquet").write_bytes((other / "sensors" / "imu.parquet").read_bytes())
    m = json.loads((run / "manifest.json").read_text())
    m["files"] = RunDir(run).file_hashes()
    write_json_atomic(run / "manifest.json", m)
    r = _cli(["validate", run])
    assert r.exit_code == 2 and "other inputs" in r.output and "sensors/imu.parquet" in r.output, r.output
    # process redoes them: then validate grades
    assert _cli(["process", run, "--quiet"]).exit_code == 0
    assert _cli(["validate", run]).exit_code == 0


def test_process_on_a_killed_run_never_makes_it_look_complete(processed_run, tmp_path):
    # a command killed while writing: the staging directory it leaves is refused by process and validate
    staging = _copy(processed_run, tmp_path / "run.partial")
    (staging / "manifest.json").unlink()
    write_json_atomic(staging / PARTIAL_MARKER, {"pid": 999999999, "command": "hdtsim run small --out run"})
    for cmd in ("process", "validate"):
        r = _cli([cmd, staging])
        assert r.exit_code == 2 and "has not finished" in r.output, r.output
    assert not (staging / "manifest.json").exists()
    # a directory without a manifest (an old killed run, a real test's data): products, but no manifest
    bare = _copy(processed_run, tmp_path / "bare")
    (bare / "manifest.json").unlink()
    r = _cli(["process", bare])
    assert r.exit_code == 0 and (bare / "products" / "traj_flight.parquet").exists()
    assert not (bare / "manifest.json").exists() and "no manifest" in r.output


def test_process_skips_what_needs_a_missing_input_and_says_so(processed_run, tmp_path):
    run = _copy(processed_run, tmp_path / "run")
    (run / "sensors" / "imu.parquet").unlink()
    r = _cli(["process", run, "--quiet"])
    assert r.exit_code == 0, r.output
    assert "skipped flight: no sensors/imu.parquet" in r.output
    assert not (run / "products" / "traj_flight.parquet").exists()  # the old product does not stay
    assert (run / "products" / "traj_flight_truth.parquet").exists() is False
    m = json.loads((run / "manifest.json").read_text())
    assert "validate" not in m["stage_io"] and "validation" not in m["extra"]


# ------------------------------------------------------------------------------------- plug-ins
PLUGIN = """
from pathlib import Path
import os
Path(os.environ["PLUGIN_MARK"]).write_text("imported")
from hdtsim.pipeline.navigation import navigate as _paper

def navigate(*args, **params):
    return _paper(*args)
"""


def test_plugins_named_by_a_run_are_not_imported_without_the_users_word(processed_run, tmp_path):
    run = _copy(processed_run, tmp_path / "run")
    m = json.loads((run / "manifest.json").read_text())
    m["config"]["pipeline"]["hazards"]["impl"] = "os:system"
    write_json_atomic(run / "manifest.json", m)
    r = _cli(["process", run])
    assert r.exit_code == 2 and len(_error_lines(r)) == 1, r.output
    assert "'os'" in r.output and "--trust-plugins" in r.output and "pipeline.hazards.impl" in r.output
    assert _cli(["validate", run]).exit_code == 0  # validate imports no stage

    # a module that says when it is imported
    (tmp_path / "mark_plugin.py").write_text(PLUGIN)
    mark = tmp_path / "imported.txt"
    m["config"]["pipeline"]["hazards"]["impl"] = "paper"
    m["config"]["pipeline"]["navigation"]["impl"] = "mark_plugin:navigate"
    write_json_atomic(run / "manifest.json", m)
    env = dict(os.environ, PLUGIN_MARK=str(mark),
               PYTHONPATH=os.pathsep.join([str(tmp_path), str(ROOT), os.environ.get("PYTHONPATH", "")]))

    def proc(*extra):
        return subprocess.run([sys.executable, "-m", "hdtsim", "process", str(run), "--quiet", *extra], cwd=tmp_path,
                              env=env, capture_output=True, text=True, timeout=600)

    r = proc()
    assert r.returncode == 2 and "mark_plugin" in r.stderr and not mark.exists(), r.stderr
    r = proc("--trust-plugins")
    assert r.returncode == 0 and mark.exists(), r.stderr
    mark.unlink()
    m = json.loads((run / "manifest.json").read_text())
    m["config"]["pipeline"]["navigation"]["impl"] = "paper"
    write_json_atomic(run / "manifest.json", m)
    r = proc("--set", "pipeline.navigation.impl=mark_plugin:navigate")  # named by the user: imported
    assert r.returncode == 0 and mark.exists(), r.stderr
