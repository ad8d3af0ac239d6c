"""Scenario configuration: built-ins validate, bad input names its field, nothing is written."""
import json
import subprocess
import sys

import pytest
import yaml

from hdtsim.campaign.scenario import Scenario, builtin_names, load_scenario
from hdtsim.core.config import ConfigError


@pytest.mark.parametrize("name", builtin_names())
def test_builtin_scenarios_validate(name):
    sc = load_scenario(name)
    assert sc.name == name
    # the resolved YAML loads back to the same scenario
    again = Scenario.model_validate(yaml.safe_load(sc.to_yaml()))
    assert again == sc


def test_builtins_exist():
    assert {"hdt1b", "small"} <= set(builtin_names())


BAD = [
    (["target.hemispheres.0.center_m=[0.2, 1.2]"], "target.hemispheres.0.center_m", "off board"),
    (["target.hemispheres.1.board=B0L", "target.hemispheres.1.center_m=[2.0, 1.22]"],
     "target.hemispheres.1.center_m", "overlaps"),
    (["target.hemispheres.0.board=NOPE"], "target.hemispheres.0.board", "unknown board"),
    (["target.boards.7.corner_m=[24.0, 3.3]"], "target.boards.7.corner_m", "off the wall"),
    (["target.boards.1.corner_m=[0.5, 2.0]"], "target.boards.1.corner_m", "overlaps"),
    (["target.boards.0.tilt_deg=[0, 5]"], "target.boards.0.tilt_deg", "into the van"),
    (["target.lights.0.position_m=[1.0, 1.0, -0.5]"], "target.lights.0.position_m", "behind the wall"),
    (["target.boards.0.width_m=0"], "target.boards.0.width_m", "greater than 0"),
    (["target.hemispheres.0.radius_m=-1"], "target.hemispheres.0.radius_m", "greater than 0"),
    (["target.wall.cout_along=3"], "target.wall.cout_along", "unknown key"),
    (["target.wall.origin_mrf_m=[0.5, 0, 300]"], "target.wall.origin_mrf_m", "track envelope"),
    (["target.ldm.range_centre_mrf_m=[2.5, 1.2, 100]"], "target.ldm.range_centre_mrf_m", "behind the target"),
    (["target.lights.1.id=W00"], "target.lights.1.id", "duplicate"),
    (["target.tessellation.tolerance_m=0"], "target.tessellation.tolerance_m", "greater than 0"),
    (["target.generator.radius.kind=choices"], "target.generator.radius.values", "non-empty"),
    (["seed=-3"], "seed", "greater than or equal"),
]


@pytest.mark.parametrize("overrides,path,reason", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_input_names_field_and_reason(overrides, path, reason):
    with pytest.raises(ConfigError) as exc:
        load_scenario("small", overrides)
    paths = [p for p, _ in exc.value.errors]
    assert path in paths, exc.value.errors
    msg = dict(exc.value.errors)[path]
    assert reason in msg, msg


def test_bad_file(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("target:\n  wall:\n    count_along: [1\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scenario(p)
    with pytest.raises(ConfigError, match="neither a built-in"):
        load_scenario(tmp_path / "missing.yaml")
    p.write_text(yaml.safe_dump({"target": {"boards": [{"id": "a", "corner_m": [0, 0], "width_m": 2}]},
                                 "sleds": {}}))
    with pytest.raises(ConfigError) as exc:
        load_scenario(p)
    assert exc.value.errors[0][0] == "sleds" and str(p) in str(exc.value)


def test_override_syntax_errors():
    with pytest.raises(ConfigError, match="a.b.c=value"):
        load_scenario("small", ["target.wall"])
    with pytest.raises(ConfigError, match="no list item"):
        load_scenario("small", ["target.boards.99.width_m=1"])


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "hdtsim", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_bad_config_exits_nonzero_and_writes_nothing(tmp_path):
    out = tmp_path / "run"
    res = _cli("target", "small", "--out", str(out), "--set", "target.lights.0.position_m=[1,1,-1]")
    assert res.returncode == 2
    assert "target.lights.0.position_m" in res.stderr and "behind the wall" in res.stderr
    assert not out.exists()


def test_cli_config_schema_scenarios(tmp_path):
    res = _cli("config", "small", "--set", "target.wall.count_up=1", "--set", "target.boards=[]",
               "--set", "target.hemispheres=[]", "--set", "target.lights=[]")
    assert res.returncode == 0, res.stderr
    doc = yaml.safe_load(res.stdout)
    assert doc["target"]["wall"]["count_up"] == 1
    res = _cli("schema")
    assert res.returncode == 0
    schema = json.loads(res.stdout)
    assert "target" in schema["properties"]
    res = _cli("scenarios")
    assert "hdt1b" in res.stdout and "small" in res.stdout
    # a file path works wherever a scenario name does
    p = tmp_path / "mine.yaml"
    p.write_text(_cli("config", "small").stdout)
    assert _cli("config", str(p)).returncode == 0
