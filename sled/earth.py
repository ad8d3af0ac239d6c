"""The Earth at the test site: WGS-84 geometry, the MRF -> ECEF -> GCI transforms, Earth rotation,
and normal gravity (Somigliana's closed formula with the second-order height correction).

Sources: NIMA TR8350.2, "Department of Defense World Geodetic System 1984", 3rd ed. (2000):
a, f, GM, omega (Table 3.1), gamma_e, gamma_p, k, m (Table 3.4), Somigliana formula (eq. 4-1),
height correction (eq. 4-3). Earth rotation angle: IERS Conventions (2010), eq. 5.15.

The MRF: origin at monument M0 (geodetic latitude, longitude, height of the site), +y along the
ellipsoid normal at M0 (up), +z horizontal at `track_azimuth_deg` east of true north, +x = y x z.
"""
from __future__ import annotations

from datetime import datetime, timezone

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose

from hdtsim.core.geodesy import (EARTH_RATE_RAD_S, GAMMA_E_M_S2, GAMMA_P_M_S2, GRAVITY_M, SOMIGLIANA_K,  # noqa: F401
                          WGS84_A_M, WGS84_B_M, WGS84_E2, WGS84_F, WGS84_GM_M3_S2, ecef_to_geodetic_xyz,
                          normal_gravity)

OMEGA_IE_ECEF = np.array([0.0, 0.0, EARTH_RATE_RAD_S])


def geodetic_to_ecef(lat_rad, lon_rad, h_m) -> np.ndarray:
    lat, lon, h = (np.asarray(v, float) for v in (lat_rad, lon_rad, h_m))
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
    return np.stack([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - WGS84_E2) + h) * np.sin(lat)], axis=-1)


def ecef_to_geodetic(p_ecef) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Latitude, longitude (rad) and ellipsoidal height (m) of (N, 3) ECEF points (core.geodesy)."""
    p = np.atleast_2d(np.asarray(p_ecef, float))
    return ecef_to_geodetic_xyz(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]),
                                np.ascontiguousarray(p[:, 2]))


def R_ecef_enu(lat_rad, lon_rad) -> np.ndarray:
    """Columns: east, north, up (the ellipsoid normal) in ECEF; (..., 3, 3)."""
    lat, lon = np.asarray(lat_rad, float), np.asarray(lon_rad, float)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    east = np.stack([-so, co, np.zeros_like(so)], axis=-1)
    north = np.stack([-sl * co, -sl * so, cl], axis=-1)
    up = np.stack([cl * co, cl * so, sl], axis=-1)
    return np.stack([east, north, up], axis=-1)


def normal_gravity_m_s2(lat_rad, h_m) -> np.ndarray:
    """|gamma| of the WGS-84 normal field (gravitation plus centrifugal) at latitude and height."""
    lat, h = np.broadcast_arrays(np.asarray(lat_rad, float), np.asarray(h_m, float))
    out = normal_gravity(np.ascontiguousarray(lat).ravel(), np.ascontiguousarray(h).ravel())
    return out.reshape(lat.shape) if lat.ndim else float(out[0])


class Site:
    """The MRF placed on the Earth (from sled.config.SiteConfig)."""

    def __init__(self, latitude_deg: float, longitude_deg: float, height_m: float, track_azimuth_deg: float,
                 release_utc: str = "2000-01-01T12:00:00Z"):
        self.latitude_deg = float(latitude_deg)
        self.longitude_deg = float(longitude_deg)
        self.height_m = float(height_m)
        self.track_azimuth_deg = float(track_azimuth_deg)
        self.release_utc = release_utc
        lat, lon = np.radians(self.latitude_deg), np.radians(self.longitude_deg)
        az = np.radians(self.track_azimuth_deg)
        enu = R_ecef_enu(lat, lon)
        z_enu = np.array([np.sin(az), np.cos(az), 0.0])  # along the track
        y_enu = np.array([0.0, 0.0, 1.0])
        x_enu = np.cross(y_enu, z_enu)
        self.R_ecef_mrf = enu @ np.column_stack([x_enu, y_enu, z_enu])
        self.t_ecef_mrf_m = geodetic_to_ecef(lat, lon, self.height_m)
        self.omega_ie_mrf = self.R_ecef_mrf.T @ OMEGA_IE_ECEF

    @staticmethod
    def from_config(site_cfg) -> "Site":
        return Site(site_cfg.latitude_deg, site_cfg.longitude_deg, site_cfg.height_m, site_cfg.track_azimuth_deg,
                    site_cfg.release_utc)

    @property
    def T_ecef_mrf(self) -> Pose:
        return Pose(Rotation.from_matrix(self.R_ecef_mrf), self.t_ecef_mrf_m.copy())

    def mrf_to_ecef(self, p_mrf) -> np.ndarray:
        return np.asarray(p_mrf, float) @ self.R_ecef_mrf.T + self.t_ecef_mrf_m

    def gravity_mrf(self, p_mrf) -> np.ndarray:
        """Normal gravity (gravitation + centrifugal of the rotating Earth) in the MRF at MRF points,
        along minus the local ellipsoid normal: (N, 3) m/s^2."""
        p = np.atleast_2d(np.asarray(p_mrf, float))
        lat, lon, h = ecef_to_geodetic(self.mrf_to_ecef(p))
        up_ecef = R_ecef_enu(lat, lon)[..., :, 2]
        g_ecef = -normal_gravity_m_s2(lat, h)[:, None] * up_ecef
        return g_ecef @ self.R_ecef_mrf

    def earth_rotation_angle_t0_rad(self) -> float:
        """ERA at release (UT1 taken as UTC): 2 pi (0.7790572732640 + 1.00273781191135448 Du)."""
        t = datetime.fromisoformat(self.release_utc.replace("Z", "+00:00"))
        if t.tzinfo is None:
            t = t.replace(tzinfo=timezone.utc)
        j2000 = datetime(2000, 1, 1, 12, 0, 0, tzinfo=timezone.utc)
        du = (t - j2000).total_seconds() / 86400.0
        frac = (0.7790572732640 + 1.00273781191135448 * du) % 1.0
        return float(2.0 * np.pi * frac)

    def describe(self) -> dict:
        return {"ellipsoid": "WGS-84", "latitude_deg": self.latitude_deg, "longitude_deg": self.longitude_deg,
                "height_m": self.height_m, "track_azimuth_deg": self.track_azimuth_deg,
                "release_utc": self.release_utc, "gravity_model": "WGS-84 normal gravity (Somigliana + height)",
                "earth_rate_rad_s": EARTH_RATE_RAD_S}
