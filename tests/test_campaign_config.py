"""Campaign files: validation across fields, sweep expansion, case ids, seeds (no case is run)."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hdtsim.campaign.campaign_config import load_campaign
from hdtsim.campaign.results import build_table, flatten
from hdtsim.campaign.sweep import load_and_expand
from hdtsim.core.config import ConfigError
from hdtsim.core.seeds import derive_seed

ROOT = Path(__file__).parent.parent
CAMPAIGN_EXAMPLES = sorted((ROOT / "examples").glob("campaign_*.yaml"))

BASE = {
    "name": "t", "base": "small", "seed": 11, "repetitions": 2, "stages": ["target"],
    "sweep": {"axes": [{"path": "target.survey.point_sigma_m", "values": [0.001, 0.01]},
                       {"path": "target.hemispheres.0.radius_m", "values": [0.9, 1.0]}]},
}


def write(tmp_path, doc, name="c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc))
    return p


def expand(tmp_path, **changes):
    doc = {**BASE, **changes}
    return load_and_expand(write(tmp_path, doc))


def test_grid_expansion_ids_and_seeds(tmp_path):
    exp = expand(tmp_path)
    assert len(exp.cases) == 8
    assert exp.param_names == ["target.survey.point_sigma_m", "target.hemispheres.0.radius_m"]
    ids = [c.case_id for c in exp.cases]
    assert len(set(ids)) == 8
    assert [c.case_id for c in expand(tmp_path).cases] == ids  # stable
    seeds = [derive_seed(11, "rep0"), derive_seed(11, "rep1")]
    for c in exp.cases:
        assert c.seed == seeds[c.rep] and c.config["seed"] == c.seed
        sc = c.scenario()
        assert sc.target.survey.point_sigma_m == c.params["target.survey.point_sigma_m"]
        assert sc.target.hemispheres[0].radius_m == c.params["target.hemispheres.0.radius_m"]
    # another campaign seed: other seeds, other ids
    other = expand(tmp_path, seed=12)
    assert not set(c.case_id for c in other.cases) & set(ids)


def test_zip_linspace_logspace_random(tmp_path):
    exp = expand(tmp_path, repetitions=1, sweep={"combine": "zip", "axes": [
        {"path": "target.survey.point_sigma_m", "linspace": [0.001, 0.003, 3]},
        {"path": "target.survey.radius_sigma_m", "logspace": [-4, -2, 3]},
        {"path": "target.hemispheres.0.radius_m", "random": {"dist": "uniform", "low": 0.8, "high": 1.0, "n": 3}}]})
    assert len(exp.cases) == 3
    assert [c.params["target.survey.point_sigma_m"] for c in exp.cases] == pytest.approx([0.001, 0.002, 0.003])
    assert [c.params["target.survey.radius_sigma_m"] for c in exp.cases] == pytest.approx([1e-4, 1e-3, 1e-2])
    r = [c.params["target.hemispheres.0.radius_m"] for c in exp.cases]
    assert all(0.8 <= v <= 1.0 for v in r) and len(set(r)) == 3
    again = expand(tmp_path, repetitions=1, sweep=exp.campaign.sweep.model_dump(mode="json"))
    assert [c.params for c in again.cases] == [c.params for c in exp.cases]  # draws from the campaign seed


def test_overrides_mapping_and_list(tmp_path):
    exp = expand(tmp_path, overrides={"target.survey.radius_sigma_m": 0.002}, sweep={"axes": []}, repetitions=1)
    assert len(exp.cases) == 1 and exp.cases[0].scenario().target.survey.radius_sigma_m == 0.002
    exp = expand(tmp_path, overrides=["target.survey.radius_sigma_m=0.004"], sweep={"axes": []}, repetitions=1)
    assert exp.cases[0].scenario().target.survey.radius_sigma_m == 0.004


@pytest.mark.parametrize("changes, must_name", [
    ({"sweep": {"axes": [{"path": "target.survey.point_sigma", "values": [0.1]}]}}, "target.survey.point_sigma"),
    ({"sweep": {"axes": [{"path": "target.surve.point_sigma_m", "values": [0.1]}]}}, "target.surve"),
    ({"sweep": {"axes": [{"path": "target.survey.point_sigma_m", "values": [0.01, -1.0]}]}},
     "target.survey.point_sigma_m"),
    ({"sweep": {"axes": [{"path": "target.hemispheres.99.radius_m", "values": [0.5]}]}}, "target.hemispheres.99"),
    ({"overrides": {"target.survey.sigma": 1}}, "target.survey.sigma"),
    ({"stages": ["target", "nosuchstage"]}, "stages.1"),
    ({"sweep": {"axes": [{"path": "target.survey.point_sigma_m", "values": [0.1], "linspace": [0, 1, 2]}]}},
     "sweep.axes.0"),
    ({"sweep": {"combine": "zip", "axes": [{"path": "target.survey.point_sigma_m", "values": [0.1, 0.2]},
                                          {"path": "target.survey.radius_sigma_m", "values": [0.1]}]}}, "zip"),
    ({"sweep": {"axes": [{"path": "target.survey.point_sigma_m", "values": [0.1, 0.1]}]}}, "same case"),
    ({"sweep": {"axes": [{"path": "target.survey.point_sigma_m", "random": {"dist": "normal", "n": 2}}]}},
     "sweep.axes.0.random.mean"),
    ({"repetitions": 0}, "repetitions"),
    ({"keep": "some"}, "keep"),
    ({"nosuchkey": 1}, "nosuchkey"),
    ({"base": "nosuchscenario"}, "nosuchscenario"),
])
def test_bad_campaign_fails_at_load_naming_the_path(tmp_path, changes, must_name):
    with pytest.raises(ConfigError) as ei:
        expand(tmp_path, **changes)
    assert must_name in str(ei.value)


def test_base_relative_to_campaign_file(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "my.yaml").write_text("name: mine\nseed: 3\n")
    exp = load_and_expand(write(tmp_path / "sub", {"base": "my.yaml", "stages": ["target"]}))
    assert exp.cases[0].scenario().name == "mine"


@pytest.mark.parametrize("path", CAMPAIGN_EXAMPLES, ids=[p.name for p in CAMPAIGN_EXAMPLES])
def test_campaign_examples_expand(path):
    cfg, _ = load_campaign(path)
    exp = load_and_expand(path)
    assert len(exp.cases) >= 2 and cfg.name


def test_flatten_and_table():
    m = {"trajectory": {"flight": {"pos_rms_m": 0.5, "n": 3}}, "hazards": {"tt": {"missed_ids": ["H1"],
         "n_detected": 19}}, "site": {"tt": {"truly_safe": True}}}
    f = flatten(m)
    assert f == {"trajectory.flight.pos_rms_m": 0.5, "trajectory.flight.n": 3, "hazards.tt.n_detected": 19,
                 "site.tt.truly_safe": True}
    rows = [{"case_id": "b", "index": 1, "point": 0, "rep": 1, "seed": 5, "status": "ok", "params": {"x.y": 1.0},
             "metrics": f},
            {"case_id": "a", "index": 0, "point": 0, "rep": 0, "seed": 4, "status": "failed", "error": "boom",
             "params": {"x.y": 1.0}, "metrics": {}}]
    t = build_table(rows, ["x.y"])
    assert t.column("case_id").to_pylist() == ["a", "b"]
    assert t.schema.field("hazards.tt.n_detected").type == "int64"
    assert t.schema.field("site.tt.truly_safe").type == "bool"
    assert t.column("trajectory.flight.pos_rms_m").to_pylist() == [None, 0.5]


def test_labels_name_whole_subtree_values(tmp_path):
    lights = load_and_expand(ROOT / "examples" / "campaign_lights.yaml")
    assert {c.params["target.lights"] for c in lights.cases} == {"wall6", "wall6_poles15_40", "all12"}
    by = {c.params["target.lights"]: len(c.scenario().target.lights) for c in lights.cases}
    assert by == {"wall6": 6, "wall6_poles15_40": 10, "all12": 12}
    with pytest.raises(ConfigError, match="labels"):
        expand(tmp_path, sweep={"axes": [{"path": "target.survey.point_sigma_m", "values": [0.1, 0.2],
                                          "labels": ["a"]}]})
