"""The plug-in registry: a table of import paths that the config checks without importing a stage."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hdtsim.pipeline import plugins
from hdtsim.pipeline.config import PipelineConfig
from hdtsim.pipeline.registry import BUILTIN, STAGE_KINDS


def test_every_builtin_resolves_to_its_function():
    assert set(BUILTIN) == set(STAGE_KINDS)
    for kind, names in BUILTIN.items():
        assert "paper" in names
        for name, path in names.items():
            fn = plugins.resolve(kind, name)
            mod, _, attr = path.partition(":")
            assert callable(fn) and fn.__module__ == mod and fn.__name__ == attr


def test_config_checks_names_without_importing_any_stage():
    code = ("import json, sys\n"
            "from hdtsim.pipeline.config import PipelineConfig\n"
            "PipelineConfig(hazards={'impl': 'paper'}, site={'impl': 'mylab.site:choose'})\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('hdtsim.pipeline'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    loaded = json.loads(out.stdout.strip().splitlines()[-1])
    assert loaded == ["hdtsim.pipeline", "hdtsim.pipeline.config", "hdtsim.pipeline.plugins",
                      "hdtsim.pipeline.registry"], loaded


def test_unknown_name_is_refused_and_a_registered_one_accepted():
    with pytest.raises(ValueError, match="hazards.impl"):
        PipelineConfig(hazards={"impl": "nonesuch"})
    calls = []

    @plugins.register("site", "test_lowest_cost")
    def lowest(maps, cfg):
        calls.append(cfg.impl)
        return "site"

    try:
        cfg = PipelineConfig(site={"impl": "test_lowest_cost"})
        assert "test_lowest_cost" in plugins.registered("site")
        assert plugins.call_stage("site", cfg.site, object()) == "site" and calls == ["test_lowest_cost"]
    finally:
        plugins._REGISTERED["site"].pop("test_lowest_cost")
    with pytest.raises(plugins.PluginError, match="unknown stage kind"):
        plugins.register("nonesuch", "x")
