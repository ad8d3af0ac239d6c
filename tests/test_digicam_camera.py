"""The digicam's camera model against OpenCV, and its configuration checks."""
import cv2
import numpy as np
import pytest
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from hdtsim.core.config import format_validation_error
from hdtsim.render.camera_model import CameraModel, RayGrid
from hdtsim.render.config import DigicamConfig


def _cam(**kw):
    return CameraModel.from_config(DigicamConfig.model_validate({"camera": kw}).camera)


def test_intrinsics_from_field_of_view():
    cam = _cam()
    assert (cam.width_px, cam.height_px) == (720, 480)
    assert np.isclose(2 * np.degrees(np.arctan(cam.width_px / 2 / cam.fx)), 12.0)
    assert (cam.cx, cam.cy) == (359.5, 239.5)


@pytest.mark.parametrize("dist", [dict(), dict(k1=-0.6, k2=2.0, p1=1e-3, p2=-2e-3, k3=-5.0), dict(k1=0.3)])
def test_projection_equals_opencv(dist):
    cam = _cam(cx_px=350.2, cy_px=245.7, aspect_ratio=1.01, **dist)
    rng = np.random.default_rng(0)
    p_mrf = rng.uniform([-80, -5, 400], [10, 15, 700], (500, 3))
    R = Rotation.from_euler("y", -4, degrees=True) * Rotation.from_matrix(np.diag([-1.0, -1, 1]))
    t = np.array([0.5, 1.6, 180.0])
    uv, front = cam.project(p_mrf, R, t)
    R_cam_mrf = R.inv()
    rvec = R_cam_mrf.as_rotvec()
    tvec = -R_cam_mrf.apply(t)
    ref, _ = cv2.projectPoints(p_mrf, rvec, tvec, cam.K, cam.dist_coeffs)
    assert front.all()
    assert np.abs(uv - ref.reshape(-1, 2)).max() < 1e-6


def test_rays_invert_the_projection():
    cam = _cam(k1=-0.5, p1=1e-3, p2=-5e-4, k2=1.0)
    rng = np.random.default_rng(1)
    u = rng.uniform(-0.5, cam.width_px - 0.5, 1000)
    v = rng.uniform(-0.5, cam.height_px - 0.5, 1000)
    d = cam.pixel_rays(u, v)
    uv, _ = cam.project_camera(d * 37.0)
    assert np.abs(uv - np.stack([u, v], 1)).max() < 1e-8
    grid = RayGrid(cam.scaled(0.25))
    c4 = cam.scaled(0.25)
    offs = np.array([[0.3, -0.2], [-0.45, 0.45]])
    pix = np.array([0, 17, c4.width_px * c4.height_px - 1])
    dd = grid.directions(pix, offs)
    uu = np.repeat(pix % c4.width_px, 2) + np.tile(offs[:, 0], 3)
    vv = np.repeat(pix // c4.width_px, 2) + np.tile(offs[:, 1], 3)
    uv, _ = c4.project_camera(dd)
    assert np.abs(uv - np.stack([uu, vv], 1)).max() < 1e-3  # local linearisation, 1/1000 px


def test_bad_config_names_the_field():
    with pytest.raises(ValidationError) as ei:
        DigicamConfig.model_validate({"exposure": {"exposure_s": 0.03}, "sequence": {"fps_hz": 60}})
    paths = [p for p, _ in format_validation_error(ei.value)]
    assert "exposure.exposure_s" in paths
    with pytest.raises(ValidationError) as ei:
        DigicamConfig.model_validate({"camera": {"k1": -40.0}})
    assert "camera.k1" in [p for p, _ in format_validation_error(ei.value)]
