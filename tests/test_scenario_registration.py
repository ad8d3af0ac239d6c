"""The registration's footprint model describes the scenario's own LIDAR (campaign/scenario.py,
Scenario._registration_knows_its_lidar): a sweep of the LIDAR's beam or receiver moves the model with it,
values set explicitly are kept, a receiver not timed by CFD gets no CFD correction."""
import pytest

from hdtsim.campaign.scenario import Scenario, load_scenario
from hdtsim.core.config import ConfigError
from hdtsim.pipeline.config import PipelineConfig, RegistrationConfig


def _reg(sets):
    return load_scenario("small", sets).pipeline.lidar_nav.registration


def test_defaults_agree_with_the_lidar_and_with_the_registration_defaults():
    d = RegistrationConfig()
    for name in ("small", "hdt1b"):
        sc = load_scenario(name)
        r = sc.pipeline.lidar_nav.registration
        assert (r.beam_divergence_mrad, r.pulse_fwhm_ns, r.cfd_fraction, r.footprint) == (
            sc.lidar.beam.divergence_mrad, sc.lidar.waveform.pulse_fwhm_ns, sc.lidar.waveform.cfd_fraction, "correct")
        assert r == d  # the built-ins resolve to the same pipeline section as before


def test_the_model_follows_the_lidar_unless_set():
    r = _reg(["lidar.beam.divergence_mrad=4.5", "lidar.waveform.pulse_fwhm_ns=3", "lidar.waveform.bin_ns=1",
              "lidar.waveform.cfd_fraction=0.3"])
    assert (r.beam_divergence_mrad, r.pulse_fwhm_ns, r.cfd_fraction, r.footprint) == (4.5, 3.0, 0.3, "correct")
    r = _reg(["lidar.beam.divergence_mrad=4.5", "pipeline.lidar_nav.registration.beam_divergence_mrad=2"])
    assert r.beam_divergence_mrad == 2.0  # a deliberately mismatched model is kept
    assert _reg(["lidar.waveform.timing=peak"]).footprint == "none"
    assert _reg(["lidar.waveform.timing=leading_edge"]).footprint == "none"
    assert _reg(["lidar.waveform.timing=peak", "pipeline.lidar_nav.registration.footprint=variance"]).footprint == "variance"
    # a built pipeline section is kept whole
    assert Scenario(lidar={"beam": {"divergence_mrad": 4.0}}, pipeline=PipelineConfig()).pipeline == PipelineConfig()


def test_a_bad_lidar_value_is_named_and_not_hidden():
    with pytest.raises(ConfigError) as ei:
        load_scenario("small", ["lidar.beam.divergence_mrad=1000"])
    assert "lidar.beam.divergence_mrad" in [p for p, _ in ei.value.errors]
    with pytest.raises(ConfigError) as ei:
        load_scenario("small", ["pipeline.lidar_nav.registration=7"])
    assert any(p.startswith("pipeline.lidar_nav.registration") for p, _ in ei.value.errors)
