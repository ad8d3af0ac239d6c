"""Product writers and readers round-trip."""
from __future__ import annotations

import json

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.rundir import RunDir
from hdtsim.pipeline.hazards import HazardConfig, MapFrame, detect_hazards
from hdtsim.pipeline.io import read_trajectory, write_maps, write_points, write_site, write_trajectory
from hdtsim.pipeline.site import select_site
from hdtsim.pipeline.trajectory import EstimatedTrajectory


def test_products_round_trip(tmp_path):
    run = RunDir(tmp_path / "RUN").create()
    t = np.linspace(0, 1, 11)
    tr = EstimatedTrajectory(t, np.column_stack([t, 0 * t, 50 * t]), Rotation.from_rotvec(np.outer(t, [0, 0.1, 0])))
    back = read_trajectory(write_trajectory(run, tr, "truth_truth"))
    np.testing.assert_allclose(back.position_m, tr.position_m)
    assert (back.rotation * tr.rotation.inv()).magnitude().max() < 1e-12 and back.name == "truth_truth"
    write_points(run, "truth_truth", np.arange(3), np.zeros(3), np.zeros(3, int), np.ones((3, 3)))
    frame = MapFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))
    u, v = np.meshgrid(np.arange(0.05, 10, 0.1), np.arange(0.05, 8, 0.1))
    pts = np.column_stack([u.ravel(), v.ravel(), 0 * u.ravel()])
    maps = detect_hazards(pts, frame, (0, 10, 0, 8), HazardConfig())
    npz = np.load(write_maps(run, "truth_truth", maps))
    assert npz["cost"].shape == maps.cost.shape and float(npz["bin_m"]) == 0.25
    site = json.loads(write_site(run, "truth_truth", select_site(maps)).read_text())
    assert site["found"] and site["trajectory"] == "truth_truth"
