"""The survey of the sled at rest (sensors/sled_survey.json): geometry, errors, file, determinism."""
from __future__ import annotations

import numpy as np
import pytest

from hdtsim.core.config import ConfigError
from hdtsim.core.rundir import RunDir, sha256_file
from hdtsim.core.sensors import read_sled_survey
from hdtsim.sled.alignment import exact_alignment
from hdtsim.sled.simulate import simulate_sled, write_sled_run
from hdtsim.sled.survey import survey_sled
from hdtsim.core.seeds import stream
from hdtsim.targets.truth import build_truth
from stats_helper import assert_draws, assert_normal, bonferroni
from test_sled_helpers import load_sections


@pytest.fixture(scope="module")
def small():
    tc, sc, ic, seed = load_sections("small")
    truth = build_truth(tc)
    return tc, sc, ic, truth, simulate_sled(sc, ic, truth, seed)


def test_survey_at_rest_is_the_rest_pose_within_its_errors(small):
    tc, sc, ic, truth, res = small
    s = res.survey
    traj = res.trajectory
    assert s.t_s == traj.t_start_s < 0
    pose = traj.pose(np.array([s.t_s]))
    p = np.asarray(pose.translation_m).reshape(3)
    R = pose.rotation[0]
    retro = p + R.apply(exact_alignment(sc).T_bench_retro.translation_m)
    # the sled is at rest through the static record: the same pose just before release
    np.testing.assert_allclose(traj.position_m([-1e-3])[0], p, atol=1e-9)
    # each error component of this one survey is a draw of N(0, sigma) (the orientation error's
    # rotation vector, turned into the MRF, too): all within the Bonferroni bound of the four groups
    a4 = bonferroni(4)
    assert_draws(s.retro_mrf_m - retro, 0.0, s.retro_sigma_m, alpha=a4, what="retro-reflector error (m)")
    assert_draws(s.T_mrf_bench.translation_m - p, 0.0, s.bench_position_sigma_m, alpha=a4, what="bench position error (m)")
    assert_draws((s.T_mrf_bench.rotation * R.inv()).as_rotvec(), 0.0, s.bench_orientation_sigma_rad, alpha=a4,
                 what="bench orientation error (rad)")
    assert 0 < np.abs(s.retro_mrf_m - retro).max()  # errors are drawn
    # the surveyed markers are the nearest ones, ids as in sensors/survey.csv (T<index>)
    assert len(s.marker_ids) == sc.survey.n_track_markers
    idx = [int(i[1:]) for i in s.marker_ids]
    d = np.linalg.norm(truth.track_marker_mrf_m - p, axis=1)
    assert set(idx) == set(np.argsort(d)[: len(idx)].tolist())
    assert_draws(s.markers_mrf_m - truth.track_marker_mrf_m[idx], 0.0, s.marker_sigma_m, alpha=a4,
                 what="track marker error (m)")


def test_survey_errors_have_the_configured_sigmas(small):
    """Over 300 seeds of the survey stream: every error component is N(0, its configured sigma)."""
    tc, sc, ic, truth, res = small
    traj = res.trajectory
    ex = exact_alignment(sc)
    t = traj.t_start_s
    pose = traj.pose(np.array([t]))
    p = np.asarray(pose.translation_m).reshape(3)
    R = pose.rotation[0]
    retro = p + R.apply(ex.T_bench_retro.translation_m)
    err = {"retro": [], "position": [], "orientation": [], "markers": []}
    for seed in range(300):
        s = survey_sled(traj, ex, truth.track_marker_mrf_m, sc, stream(seed, "sled.survey"))
        idx = [int(i[1:]) for i in s.marker_ids]
        err["retro"].append(s.retro_mrf_m - retro)
        err["position"].append(s.T_mrf_bench.translation_m - p)
        err["orientation"].append((s.T_mrf_bench.rotation * R.inv()).as_rotvec())
        err["markers"].append(s.markers_mrf_m - truth.track_marker_mrf_m[idx])
    cfg = sc.survey
    a4 = bonferroni(4)
    assert_normal(err["retro"], 0.0, cfg.retro_position_sigma_mm * 1e-3, alpha=a4, what="retro-reflector error (m)")
    assert_normal(err["position"], 0.0, cfg.bench_position_sigma_mm * 1e-3, alpha=a4, what="bench position error (m)")
    assert_normal(err["orientation"], 0.0, cfg.bench_orientation_sigma_mrad * 1e-3, alpha=a4,
                  what="bench orientation error (rad)")
    assert_normal(err["markers"], 0.0, cfg.marker_position_sigma_mm * 1e-3, alpha=a4, what="track marker error (m)")


def test_zero_sigma_survey_is_exact_and_time_is_checked(small):
    tc, sc, ic, truth, res = small
    cfg = sc.survey.model_copy(update={"retro_position_sigma_mm": 0.0, "bench_position_sigma_mm": 0.0,
                                       "bench_orientation_sigma_mrad": 0.0, "marker_position_sigma_mm": 0.0,
                                       "time_s": -0.5})
    s = survey_sled(res.trajectory, exact_alignment(sc), truth.track_marker_mrf_m, cfg, stream(1, "sled.survey"))
    pose = res.trajectory.pose(np.array([-0.5]))
    np.testing.assert_allclose(s.T_mrf_bench.translation_m, np.asarray(pose.translation_m).reshape(3), atol=1e-12)
    assert (s.T_mrf_bench.rotation * pose.rotation[0].inv()).magnitude() < 1e-12
    bad = cfg.model_copy(update={"time_s": res.trajectory.t_start_s - 1.0})
    with pytest.raises(ConfigError, match="survey.time_s"):
        survey_sled(res.trajectory, exact_alignment(sc), truth.track_marker_mrf_m, bad, stream(1, "sled.survey"))


def test_sled_survey_file_round_trip_and_determinism(tmp_path, small):
    tc, sc, ic, truth, res = small
    a = RunDir(tmp_path / "a")
    write_sled_run(a, res, sc)
    back = read_sled_survey(a.sensors / "sled_survey.json")
    np.testing.assert_allclose(back.retro_mrf_m, res.survey.retro_mrf_m, rtol=0, atol=0)
    np.testing.assert_allclose(back.T_mrf_bench.translation_m, res.survey.T_mrf_bench.translation_m, rtol=0, atol=0)
    np.testing.assert_allclose(back.T_mrf_bench.rotation.as_quat(), res.survey.T_mrf_bench.rotation.as_quat(),
                               rtol=0, atol=0)
    assert back.marker_ids == res.survey.marker_ids
    np.testing.assert_array_equal(back.markers_mrf_m, res.survey.markers_mrf_m)
    b = RunDir(tmp_path / "b")
    write_sled_run(b, simulate_sled(sc, ic, truth, 1), sc)
    assert sha256_file(a.sensors / "sled_survey.json") == sha256_file(b.sensors / "sled_survey.json")
    with pytest.raises(ValueError, match="not a sled survey"):
        from hdtsim.core.sensors import SledSurvey

        SledSurvey.from_json({"format": "x"})
