"""The public API: the docs' example runs as written; the package installs under one name."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _example() -> str:
    text = (ROOT / "docs" / "api.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "docs/api.md has no python example"
    return blocks[0]


@pytest.mark.slow
def test_docs_api_example_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(_example(), "docs/api.md", "exec"), ns)  # noqa: S102
    assert (tmp_path / "runs" / "api-run" / "manifest.json").exists()
    assert (tmp_path / "runs" / "api-run" / "validation" / "metrics.json").exists()
    assert ns["returns"].num_rows > 0 and ns["metrics"]["hazards"]["n_true"] >= 1


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(extra)
    return env


def test_no_generic_top_level_packages(tmp_path):
    """Installed, hdtsim claims one top-level name: `import pipeline` finds nothing of ours."""
    code = ("import importlib.util as u, hdtsim, hdtsim.pipeline.config, hdtsim.core.rundir\n"
            "bad = [n for n in ('core','targets','sled','render','lidarsim','pipeline','validation','campaign')\n"
            "       if u.find_spec(n) is not None]\n"
            "print(hdtsim.__version__); print(bad)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=_clean_env())
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[1] == "[]", r.stdout


def test_users_pipeline_folder_on_pythonpath_does_not_break_the_cli(tmp_path):
    user = tmp_path / "mine"
    (user / "pipeline").mkdir(parents=True)
    (user / "pipeline" / "__init__.py").write_text("raise ImportError('the user pipeline package')\n")
    (user / "pipeline" / "config.py").write_text("X = 1\n")
    env = _clean_env(PYTHONPATH=str(user))
    r = subprocess.run([sys.executable, "-m", "hdtsim", "scenarios"], cwd=tmp_path, capture_output=True,
                       text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert "hdt1b" in r.stdout
    r = subprocess.run([sys.executable, "-m", "hdtsim", "config", "small", "--set", "seed=4"], cwd=tmp_path,
                       capture_output=True, text=True, env=env)
    assert r.returncode == 0 and "seed: 4" in r.stdout, r.stderr


def test_version_and_help():
    from hdtsim import __version__

    r = subprocess.run([sys.executable, "-m", "hdtsim", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == f"hdtsim {__version__}"
    r = subprocess.run([sys.executable, "-m", "hdtsim", "-h"], capture_output=True, text=True)
    assert r.returncode == 0 and "Usage" in r.stdout and "run" in r.stdout
    assert (ROOT / "hdtsim" / "py.typed").exists()


def test_public_functions_are_typed():
    import inspect

    import hdtsim
    from hdtsim import api

    for name in ("scenario", "run", "target", "simulate", "scan", "digicam", "process", "validate", "read_table"):
        fn = getattr(hdtsim, name)
        assert fn is getattr(api, name)
        sig = inspect.signature(fn)
        assert sig.return_annotation is not inspect.Signature.empty, name
        assert all(p.annotation is not inspect.Parameter.empty for p in sig.parameters.values()), name


@pytest.mark.slow
def test_wheel_installs_one_top_level_package(tmp_path):
    """`pip install .` puts one name into site-packages: hdtsim (with the scenarios and py.typed)."""
    import glob
    import venv

    whl = tmp_path / "whl"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w",
                        str(whl), str(ROOT)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    wheel = glob.glob(str(whl / "hdtsim-*.whl"))[0]
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", wheel],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    site = Path(glob.glob(str(env_dir / "lib" / "python*" / "site-packages"))[0])
    ours = sorted(p.name for p in site.iterdir() if p.name.startswith("hdtsim") or p.name in (
        "core", "targets", "sled", "render", "lidarsim", "pipeline", "validation", "campaign"))
    assert ours[0] == "hdtsim" and all(n.startswith("hdtsim") for n in ours), ours
    for sub in ("core", "targets", "sled", "render", "lidarsim", "pipeline", "validation", "campaign"):
        assert (site / "hdtsim" / sub / "__init__.py").exists(), sub
    assert (site / "hdtsim" / "campaign" / "scenarios" / "hdt1b.yaml").exists()
    assert (site / "hdtsim" / "py.typed").exists()
