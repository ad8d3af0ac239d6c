"""Shared fixtures. Builds go to a per-session cache so tests never touch the user's cache."""
from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    root = tmp_path_factory.mktemp("hdtsim_cache")
    # keep the (slow to compute, machine-specific) LLVM probe verdicts of the user's cache
    user_probe = Path(os.environ.get("HDTSIM_CACHE", Path.home() / ".cache" / "hdtsim")) / "llvm_probe.json"
    if user_probe.exists():
        (root / "llvm_probe.json").write_bytes(user_probe.read_bytes())
    old = os.environ.get("HDTSIM_CACHE")
    os.environ["HDTSIM_CACHE"] = str(root)
    yield root
    if old is None:
        os.environ.pop("HDTSIM_CACHE", None)
    else:
        os.environ["HDTSIM_CACHE"] = old


@pytest.fixture(scope="session")
def small_scenario():
    from hdtsim.campaign.scenario import load_scenario

    return load_scenario("small")


@pytest.fixture(scope="session")
def small_run(tmp_path_factory, small_scenario, _isolated_cache):
    """A run directory holding the built `small` target (truth/ and sensors/survey.csv)."""
    from hdtsim.core.rundir import RunDir
    from hdtsim.targets.build import build_target_into_run

    run = RunDir(tmp_path_factory.mktemp("small_run"))
    res = build_target_into_run(small_scenario.target, run, small_scenario.seed)
    return run, res
