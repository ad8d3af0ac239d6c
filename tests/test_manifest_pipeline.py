"""Processing a run again takes the pipeline section of its manifest: `hdtsim process` and
hdtsim.api.process read it through one function (campaign.runner.manifest_pipeline_config), so a bad
value in a manifest is one ConfigError naming the dotted field for both, never a pydantic traceback."""
import pytest

from hdtsim.campaign.runner import manifest_pipeline_config
from hdtsim.core.config import ConfigError
from hdtsim.core.rundir import RunDir


def _run(tmp_path, pipeline: dict) -> RunDir:
    run = RunDir(tmp_path / "r").create()
    run.write_manifest(config={"pipeline": pipeline}, seed=1, stage="run", timings_s={})
    return run


def test_the_manifests_pipeline_section_with_overrides(tmp_path):
    run = _run(tmp_path, {"navigation": {"output_rate_hz": 10.0}})
    cfg, source = manifest_pipeline_config(run)
    assert cfg.navigation.output_rate_hz == 10.0 and source.endswith("manifest.json")
    cfg, _ = manifest_pipeline_config(run, ["pipeline.navigation.output_rate_hz=20"])
    assert cfg.navigation.output_rate_hz == 20.0


def test_no_manifest_gives_the_defaults(tmp_path):
    from hdtsim.pipeline.config import PipelineConfig

    cfg, source = manifest_pipeline_config(RunDir(tmp_path / "empty").create())
    assert cfg == PipelineConfig() and source.startswith("defaults")


@pytest.mark.parametrize("use_api", [False, True])
def test_a_bad_manifest_value_is_a_config_error_naming_the_field(tmp_path, use_api):
    run = _run(tmp_path, {"navigation": {"output_rate_hz": -5.0}})
    with pytest.raises(ConfigError, match=r"pipeline\.navigation\.output_rate_hz"):
        if use_api:
            from hdtsim import api

            api.process(run.root)
        else:
            manifest_pipeline_config(run)


def test_an_override_outside_the_pipeline_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="only pipeline"):
        manifest_pipeline_config(_run(tmp_path, {}), ["lidar.noise=false"])
