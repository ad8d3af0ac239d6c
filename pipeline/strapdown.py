"""Strapdown inertial navigation in the MRF (an Earth-fixed frame) from LN-200 increments.

Each IMU record k holds the delta-angle dθ_k = ∫ω_ib^b dt and delta-velocity dv_k = ∫f^b dt over
its interval (length Δt, ending at t_k). With the previous record's increments (two-sample
algorithms, Savage, "Strapdown Inertial Navigation Integration Algorithm Design", JGCD 21(1-2), 1998):

  coning    φ_k   = dθ_k + (1/12) dθ_{k-1} × dθ_k
  sculling  dv'_k = dv_k + ½ dθ_k × dv_k + (1/12)(dθ_{k-1} × dv_k + dv_{k-1} × dθ_k)
  attitude  C_k   = exp(-[ω_ie Δt ×]) C_{k-1} exp([φ_k ×])         (C = R_mrf_imu, ω_ie in the MRF)
  velocity  v_k   = v_{k-1} + (I - ½[ω_ie Δt ×]) C_{k-1} dv'_k + (g(p) - 2 ω_ie × v) Δt
  position  p_k   = p_{k-1} + ½ (v_{k-1} + v_k) Δt

g(p) is WGS-84 normal gravity (gravitation plus centrifugal, Somigliana's formula with the
second-order height correction, NIMA TR8350.2 eqs. 4-1 and 4-3) along the ellipsoid normal at p,
with p mapped to ECEF through the surveyed T_ecef_mrf. The recursion is compiled with numba.
"""
from __future__ import annotations

import numba
import numpy as np

from hdtsim.core.geodesy import EARTH_RATE_RAD_S, ecef_to_geodetic_xyz, normal_gravity  # noqa: F401  (shared with sled/)


@numba.njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@numba.njit(cache=True)
def _expm(phi):
    """Rodrigues: exp([φ×])."""
    th2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    K = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    if th2 < 1e-12:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        th = np.sqrt(th2)
        a = np.sin(th) / th
        b = (1.0 - np.cos(th)) / th2
    return np.eye(3) + a * K + b * (K @ K)


@numba.njit(cache=True)
def gravity_mrf(p, R_ecef_mrf, t_ecef_mrf):
    """WGS-84 normal gravity vector (m/s^2) in the MRF at MRF point p."""
    r = R_ecef_mrf @ p + t_ecef_mrf
    lat, lon, h = ecef_to_geodetic_xyz(r[0], r[1], r[2])
    g = normal_gravity(lat, h)
    up = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    return -g * (R_ecef_mrf.T @ up)


@numba.njit(cache=True)
def integrate(C0, v0, p0, dtheta, dvel, dt, bg, ba, w_ie, R_ecef_mrf, t_ecef_mrf, prev_dth, prev_dv):
    """Run the recursion over N records; returns C (N,3,3), v (N,3), p (N,3), f_n (N,3) (specific
    force in the MRF, for the filter), and the last corrected increments (for the next call)."""
    N = dtheta.shape[0]
    Cs = np.empty((N, 3, 3))
    vs = np.empty((N, 3))
    ps = np.empty((N, 3))
    fs = np.empty((N, 3))
    C = C0.copy()
    v = v0.copy()
    p = p0.copy()
    pth = prev_dth.copy()
    pdv = prev_dv.copy()
    for k in range(N):
        h = dt[k]
        dth = dtheta[k] - bg * h
        dvk = dvel[k] - ba * h
        phi = dth + _cross(pth, dth) / 12.0
        dvb = dvk + 0.5 * _cross(dth, dvk) + (_cross(pth, dvk) + _cross(pdv, dth)) / 12.0
        wdt = w_ie * h
        dvn = C @ dvb
        dvn = dvn - 0.5 * _cross(wdt, dvn)
        pm = p + 0.5 * h * v
        g = gravity_mrf(pm, R_ecef_mrf, t_ecef_mrf)
        # Coriolis at the midpoint velocity (one predictor step)
        vpred = v + dvn + (g - 2.0 * _cross(w_ie, v)) * h
        vm = 0.5 * (v + vpred)
        vn = v + dvn + (g - 2.0 * _cross(w_ie, vm)) * h
        p = p + 0.5 * h * (v + vn)
        v = vn
        C = _expm(-wdt) @ C @ _expm(phi)
        Cs[k] = C
        vs[k] = v
        ps[k] = p
        fs[k] = dvn / h
        pth = dth
        pdv = dvk
    return Cs, vs, ps, fs, pth, pdv
