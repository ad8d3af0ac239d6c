"""The LN-200 IMU: exact inertial increments from the trajectory, and the sensor's error model.

Exact increments over the sample interval [t_{k-1}, t_k] in the IMU frame s:

    dtheta_k = int w_is^s dt,     w_is^s = w_es^s + R_mrf_s^T w_ie^mrf
    dv_k     = int f^s dt,        f^s    = R_mrf_s^T (a_s + 2 w_ie^mrf x v_s - g(p_s))

(a_s, v_s, p_s: acceleration, velocity, position of the IMU origin relative to the Earth-fixed MRF;
g: WGS-84 normal gravity). The integrals are Gauss-Legendre quadratures on every piece between
the trajectory's spline knots (where the integrand is smooth), summed per interval: the
increments carry the coning and sculling of the true motion, as the real gyros' integrated rate
and the accelerometers' integrated specific force do.

Errors (per axis, one-sigma; see docs/sled.md):
    dtheta_meas = Q[ (I + S_g + M_g) dtheta + (b_g0 + b_g(t)) dt + N_g sqrt(dt) n ]
    dv_meas     = Q[ (I + S_a + M_a) dv     + (b_a0 + b_a(t)) dt + N_a sqrt(dt) n ]
with S diagonal scale-factor errors, M off-diagonal misalignment, b0 turn-on bias, b(t) a flicker
(bias-instability) process built as a sum of Gauss-Markov processes, N the random walk, and Q the
quantiser with its residual carried to the next sample (counts are never lost).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from hdtsim.core.frames import Pose
from hdtsim.sled.alignment import sensor_kinematics
from hdtsim.sled.earth import Site

DEG_PER_H = np.pi / 180.0 / 3600.0  # rad/s
DEG_PER_SQRT_H = np.pi / 180.0 / 60.0  # rad/sqrt(s)
MICRO_G = 9.80665e-6  # m/s^2
FLICKER_ALLAN_FACTOR = np.sqrt(2.0 * np.log(2.0) / np.pi)  # 0.664: ADEV floor / B (IEEE Std 952)


def inertial_rates(traj, T_bench_s: Pose, site: Site, t) -> tuple[np.ndarray, np.ndarray]:
    """w_is^s (rad/s) and f^s (m/s^2) of a sensor frame at times t."""
    kin = sensor_kinematics(traj, T_bench_s, t)
    R = kin["rotation"]
    w_ie = site.omega_ie_mrf
    w = kin["angular_velocity_rad_s"] + R.inv().apply(w_ie)
    f_mrf = kin["acceleration_m_s2"] + 2.0 * np.cross(w_ie, kin["velocity_m_s"]) - site.gravity_mrf(kin["position_m"])
    return w, R.inv().apply(f_mrf)


def exact_increments(traj, T_bench_imu: Pose, site: Site, t_bounds: np.ndarray, nodes: int = 4):
    """Exact dtheta, dv (N, 3) over the intervals between consecutive t_bounds (N + 1 times)."""
    t_bounds = np.asarray(t_bounds, float)
    knots = traj.knots_s[(traj.knots_s > t_bounds[0]) & (traj.knots_s < t_bounds[-1])]
    edges = np.union1d(t_bounds, knots)
    owner = np.searchsorted(t_bounds, edges[:-1], side="right") - 1  # interval of every piece
    x, wq = np.polynomial.legendre.leggauss(nodes)
    a, b = edges[:-1, None], edges[1:, None]
    tq = (0.5 * (b - a) * x[None, :] + 0.5 * (a + b)).ravel()
    wts = (0.5 * (b - a) * wq[None, :]).ravel()
    w, f = inertial_rates(traj, T_bench_imu, site, tq)
    piece_owner = np.repeat(owner, nodes)
    n = len(t_bounds) - 1
    dth = np.column_stack([np.bincount(piece_owner, weights=wts * w[:, i], minlength=n) for i in range(3)])
    dv = np.column_stack([np.bincount(piece_owner, weights=wts * f[:, i], minlength=n) for i in range(3)])
    return dth, dv


# ------------------------------------------------------------------------------ stochastic models
def gauss_markov_allan_variance(tau, sigma, corr_time):
    """Allan variance of a first-order Gauss-Markov rate process (stationary std sigma)."""
    tau = np.asarray(tau, float)
    T = corr_time
    qc = 2.0 * sigma * sigma / T
    r = tau / T
    return qc * T * T / tau * (1.0 - (3.0 - 4.0 * np.exp(-r) + np.exp(-2.0 * r)) / (2.0 * r))


def flicker_components(bias_instability: float, band_s: tuple[float, float]) -> tuple[np.ndarray, float]:
    """Correlation times (log-spaced, 3 per decade over the band) and the common std of the
    Gauss-Markov processes whose sum has an Allan-deviation floor of 0.664 B at the band's
    geometric centre."""
    lo, hi = band_s
    n = max(2, int(np.ceil(3.0 * np.log10(hi / lo))) + 1)
    T = np.geomspace(lo, hi, n)
    tau_mid = np.sqrt(lo * hi)
    unit = np.sqrt(np.sum(gauss_markov_allan_variance(tau_mid, 1.0, T)))
    sigma = FLICKER_ALLAN_FACTOR * bias_instability / unit if bias_instability > 0 else 0.0
    return T, sigma


@njit(cache=True)
def gauss_markov_filter(c: float, phi: float, w: np.ndarray, z0: np.ndarray) -> np.ndarray:
    """y[k] = phi y[k-1] + c w[k] down each column of w (n, axes), started from phi y[-1] = z0:
    scipy.signal.lfilter([c], [1, -phi], w, axis=0, zi=z0[None, :]) operation for operation (its
    transposed direct form: y = z + c w, then z = w 0 - y (-phi)), so bit-identical, without
    importing scipy.signal (a second of start-up)."""
    n, m = w.shape
    y = np.empty((n, m))
    for j in range(m):
        z = z0[j]
        for k in range(n):
            yk = z + c * w[k, j]
            y[k, j] = yk
            z = w[k, j] * 0.0 - yk * (-phi)
    return y


def flicker_noise(n: int, dt: float, bias_instability: float, band_s, rng: np.random.Generator,
                  axes: int = 3) -> np.ndarray:
    """(n, axes) bias-instability process: a sum of stationary Gauss-Markov processes."""
    out = np.zeros((n, axes))
    T, sigma = flicker_components(bias_instability, band_s)
    for Tj in T:
        phi = np.exp(-dt / Tj)
        x0 = rng.standard_normal(axes) * sigma
        w = rng.standard_normal((n, axes))
        if sigma == 0.0:
            continue
        c = sigma * np.sqrt(1.0 - phi * phi)
        out += gauss_markov_filter(float(c), float(phi), w, phi * x0)
    return out


def quantise(x: np.ndarray, lsb: float) -> np.ndarray:
    """Quantise increments to the LSB, carrying the residual (cumulative counts are exact)."""
    if lsb <= 0:
        return x
    counts = np.round(np.cumsum(x, axis=0) / lsb)
    return np.diff(counts, axis=0, prepend=np.zeros((1, x.shape[1]))) * lsb


@dataclass(frozen=True)
class ImuErrorState:
    """The drawn constant errors of one run (for the record in truth/)."""

    gyro_bias_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray
    gyro_matrix: np.ndarray  # I + S + M
    accel_matrix: np.ndarray


def _error_matrix(rng, sf_ppm: float, mis_mrad: float) -> np.ndarray:
    s = rng.standard_normal(3) * sf_ppm * 1e-6
    m = rng.standard_normal((3, 3)) * mis_mrad * 1e-3
    np.fill_diagonal(m, 0.0)
    return np.eye(3) + np.diag(s) + m


def apply_imu_errors(dtheta: np.ndarray, dv: np.ndarray, dt: float, imu_cfg, rng: np.random.Generator):
    """The measured increments and the drawn constant errors. Draw order is fixed: constants
    (gyro bias, accel bias, gyro matrix, accel matrix), then white noise (gyro, accel), then the
    flicker processes (gyro, accel)."""
    g, a = imu_cfg.gyro, imu_cfg.accel
    n = len(dtheta)
    bg = rng.standard_normal(3) * g.turn_on_bias_deg_per_h * DEG_PER_H
    ba = rng.standard_normal(3) * a.turn_on_bias_ug * MICRO_G
    Mg = _error_matrix(rng, g.scale_factor_ppm, g.misalignment_mrad)
    Ma = _error_matrix(rng, a.scale_factor_ppm, a.misalignment_mrad)
    ng = rng.standard_normal((n, 3)) * g.angle_random_walk_deg_per_sqrt_h * DEG_PER_SQRT_H * np.sqrt(dt)
    na = rng.standard_normal((n, 3)) * a.velocity_random_walk_ug_per_sqrt_hz * MICRO_G * np.sqrt(dt)
    fg = flicker_noise(n, dt, g.bias_instability_deg_per_h * DEG_PER_H, imu_cfg.flicker_band_s, rng)
    fa = flicker_noise(n, dt, a.bias_instability_ug * MICRO_G, imu_cfg.flicker_band_s, rng)
    dth_m = dtheta @ Mg.T + (bg + fg) * dt + ng
    dv_m = dv @ Ma.T + (ba + fa) * dt + na
    dth_m = quantise(dth_m, g.quantisation_rad)
    dv_m = quantise(dv_m, a.quantisation_m_s)
    return dth_m, dv_m, ImuErrorState(bg, ba, Mg, Ma)


def simulate_imu(traj, T_bench_imu: Pose, site: Site, imu_cfg, rng: np.random.Generator):
    """The LN-200 record over the whole trajectory: time tags (end of each interval), exact and
    measured increments, and the drawn errors."""
    t_b = traj.sample_times(imu_cfg.rate_hz)
    dth, dv = exact_increments(traj, T_bench_imu, site, t_b, imu_cfg.quadrature_nodes)
    dt = 1.0 / imu_cfg.rate_hz
    if imu_cfg.errors_on:
        dth_m, dv_m, state = apply_imu_errors(dth, dv, dt, imu_cfg, rng)
    else:
        dth_m, dv_m, state = dth.copy(), dv.copy(), None
    return {"t_s": t_b[1:], "dtheta_exact": dth, "dv_exact": dv, "dtheta": dth_m, "dv": dv_m, "errors": state}
