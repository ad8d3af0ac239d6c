"""The digicam's geometric model: a pinhole with OpenCV's distortion (k1, k2, p1, p2, k3) and skew.

Camera frame C (OpenCV): x right, y down, z forward. For p_cam = (X, Y, Z), Z > 0:
    x' = X/Z, y' = Y/Z, r^2 = x'^2 + y'^2, radial = 1 + k1 r^2 + k2 r^4 + k3 r^6
    x'' = x' radial + 2 p1 x' y' + p2 (r^2 + 2 x'^2)
    y'' = y' radial + p1 (r^2 + 2 y'^2) + 2 p2 x' y'
    u = fx x'' + skew y'' + cx,   v = fy y'' + cy
Pixel centres are at integer (u, v) (OpenCV's convention). With skew = 0 this is exactly
cv2.projectPoints; the inverse (a pixel to its ray) is Newton's method on the distortion. The
distortion, its Jacobian and its inverse are hdtsim.core.lens's. Pure numpy, float64, vectorised.
"""
from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core import lens


@dataclass(frozen=True)
class CameraModel:
    width_px: int
    height_px: int
    fx: float
    fy: float
    cx: float
    cy: float
    skew: float
    dist: tuple[float, float, float, float, float]  # k1, k2, p1, p2, k3 (OpenCV order)
    pixel_pitch_m: float = 6.0e-6
    f_number: float = 2.8

    @staticmethod
    def from_config(cfg) -> "CameraModel":
        """From a render.config.CameraConfig."""
        fx = (cfg.width_px / 2) / math.tan(math.radians(cfg.hfov_deg) / 2)
        cx = (cfg.width_px - 1) / 2 if cfg.cx_px is None else cfg.cx_px
        cy = (cfg.height_px - 1) / 2 if cfg.cy_px is None else cfg.cy_px
        return CameraModel(cfg.width_px, cfg.height_px, fx, fx * cfg.aspect_ratio, cx, cy, cfg.skew,
                           (cfg.k1, cfg.k2, cfg.p1, cfg.p2, cfg.k3), cfg.pixel_pitch_m, cfg.f_number)

    # ------------------------------------------------------------------------------ matrices
    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.array(self.dist, dtype=float)

    @property
    def focal_length_m(self) -> float:
        return self.fx * self.pixel_pitch_m

    @property
    def aperture_m(self) -> float:
        return self.focal_length_m / self.f_number

    def scaled(self, factor: float) -> "CameraModel":
        """`factor` times the pixels per axis, same field of view, same pixel pitch and f-number (a
        smaller sensor behind a shorter lens: the same exposure per pixel). For small test images."""
        w, h = int(round(self.width_px * factor)), int(round(self.height_px * factor))
        return CameraModel(w, h, self.fx * factor, self.fy * factor, (self.cx + 0.5) * factor - 0.5,
                           (self.cy + 0.5) * factor - 0.5, self.skew * factor, self.dist,
                           self.pixel_pitch_m, self.f_number)

    # ------------------------------------------------------------------------------ forward
    def distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return lens.distort(x, y, self.dist)

    def normalized_to_pixels(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        xd, yd = self.distort(np.asarray(x, float), np.asarray(y, float))
        return np.stack([self.fx * xd + self.skew * yd + self.cx, self.fy * yd + self.cy], axis=-1)

    def project_camera(self, p_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) of camera-frame points (N, 3), and whether each is in front (Z > 0).
        Points behind the camera get NaN pixels."""
        p = np.asarray(p_cam, float).reshape(-1, 3)
        front = p[:, 2] > 1e-9
        z = np.where(front, p[:, 2], np.nan)
        uv = self.normalized_to_pixels(p[:, 0] / z, p[:, 1] / z)
        return uv, front

    def project(self, points_mrf: np.ndarray, R_mrf_cam: Rotation, t_mrf_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels of MRF points seen by a camera at pose (R_mrf_cam, t_mrf_cam) (one pose)."""
        p_cam = R_mrf_cam.inv().apply(np.asarray(points_mrf, float) - np.asarray(t_mrf_cam, float))
        return self.project_camera(p_cam)

    def in_image(self, uv: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            return ((u >= -0.5 + margin_px) & (u <= self.width_px - 0.5 - margin_px)
                    & (v >= -0.5 + margin_px) & (v <= self.height_px - 0.5 - margin_px))

    # ------------------------------------------------------------------------------ inverse
    def pixels_to_normalized(self, u: np.ndarray, v: np.ndarray, iterations: int = 8) -> tuple[np.ndarray, np.ndarray]:
        """Undistorted normalized coordinates (x', y') of pixels: Newton on the distortion."""
        u = np.asarray(u, float)
        v = np.asarray(v, float)
        yd = (v - self.cy) / self.fy
        xd = (u - self.cx - self.skew * yd) / self.fx
        return lens.undistort(xd, yd, self.dist, iterations)

    def pixel_rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Unit ray directions (N, 3) in the camera frame through pixel positions (u, v)."""
        x, y = self.pixels_to_normalized(u, v)
        d = np.stack([x, y, np.ones_like(x)], axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def apparent_radius_px(self, p_cam: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
        """An upper bound of a sphere's image radius in pixels (distortion stretch included)."""
        p = np.asarray(p_cam, float).reshape(-1, 3)
        dist = np.linalg.norm(p, axis=1)
        s = np.clip(np.asarray(radius_m, float) / np.maximum(dist, 1e-9), 0, 0.999)
        half_angle = np.arcsin(s)
        z = np.maximum(p[:, 2], 1e-9)
        off = np.hypot(p[:, 0], p[:, 1]) / z
        # d(tan)/d(angle) off axis: 1 + tan^2; the distortion's local stretch is at most ~(1 + 3|k1| r^2 ...)
        k1, k2, p1, p2, k3 = self.dist
        stretch = lens.radial_slope(off, abs(k1), abs(k2), abs(k3)) + 6 * (abs(p1) + abs(p2)) * off
        return max(self.fx, self.fy) * np.tan(half_angle) * (1 + off ** 2) * stretch + abs(self.skew) * np.tan(half_angle)


_GRIDS: dict[tuple, "RayGrid"] = {}
_GRIDS_SIZE = 2


class RayGrid:
    """Undistorted normalized coordinates of every pixel centre and their Jacobian d(x', y')/d(u, v),
    so sub-pixel sample rays are a cheap local linearisation of the exact inverse (its second-order
    error is below 1e-9 rad for the distortions of a narrow lens)."""

    def __init__(self, cam: CameraModel):
        W, H = cam.width_px, cam.height_px
        vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
        u, v = uu.ravel(), vv.ravel()
        x, y = cam.pixels_to_normalized(u, v, iterations=10)
        # the Jacobian d(x', y')/d(u, v): the inverse of the forward model's d(u, v)/d(x', y') at (x', y')
        _, _, a11, a12, a21, a22 = lens.distort_jacobian(x, y, cam.dist)  # d(x'', y'')/d(x', y')
        m11, m12 = cam.fx * a11 + cam.skew * a21, cam.fx * a12 + cam.skew * a22  # d u / d(x', y')
        m21, m22 = cam.fy * a21, cam.fy * a22  # d v / d(x', y')
        det = m11 * m22 - m12 * m21
        self.width_px = W
        self.xy0 = np.stack([x, y], axis=1)
        # columns: dx'/du, dy'/du, dx'/dv, dy'/dv
        self.J = np.stack([m22 / det, -m21 / det, -m12 / det, m11 / det], axis=1)

    @classmethod
    def of(cls, cam: CameraModel) -> "RayGrid":
        """The ray grid of `cam`, computed once per process per camera (the last _GRIDS_SIZE cameras,
        keyed by the camera's values; read-only arrays): a campaign worker's cases share it."""
        key = tuple(np.asarray(v, float).tobytes() if isinstance(v, (np.ndarray, list, tuple)) else v
                    for v in dataclasses.astuple(cam))
        grid = _GRIDS.get(key)
        if grid is None:
            grid = cls(cam)
            grid.xy0.flags.writeable = False
            grid.J.flags.writeable = False
            while len(_GRIDS) >= _GRIDS_SIZE:
                _GRIDS.pop(next(iter(_GRIDS)))
            _GRIDS[key] = grid
        return grid

    def drjit_arrays(self) -> list:
        """x', y' and the four Jacobian columns as Dr.Jit float32 arrays (mi.Float), made once per grid
        (the digicam's casts and every calibration view gather from them)."""
        arrays = getattr(self, "_drjit", None)
        if arrays is None:
            from hdtsim.render.variant import mitsuba

            mi = mitsuba()
            f32 = lambda a: mi.Float(np.ascontiguousarray(a, np.float32))  # noqa: E731
            arrays = [f32(self.xy0[:, 0]), f32(self.xy0[:, 1])] + [f32(self.J[:, k]) for k in range(4)]
            self._drjit = arrays
        return arrays

    def directions(self, pix: np.ndarray, offs: np.ndarray) -> np.ndarray:
        """Camera-frame (unnormalised, z = 1) directions (P*S, 3) of the sub-pixel samples `offs`
        (S, 2) of pixels `pix` (flat indices), pixel-major."""
        J = self.J[pix]
        x = self.xy0[pix, 0:1] + J[:, 0:1] * offs[None, :, 0] + J[:, 2:3] * offs[None, :, 1]
        y = self.xy0[pix, 1:2] + J[:, 1:2] * offs[None, :, 0] + J[:, 3:4] * offs[None, :, 1]
        return np.stack([x.ravel(), y.ravel(), np.ones(x.size)], axis=1)
