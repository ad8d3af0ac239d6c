"""Flight trajectory: the strapdown recursion (pipeline.strapdown) inside an error-state Kalman
filter with the LN-200 error model (paper: "Flight Trajectory Generation" — IMU alone, initialised
from the ground-truth starting pose).

Error state (15): δp, δv (MRF), ψ (attitude error, C_true = exp([ψ×]) C), δb_g, δb_a (IMU frame).
  δp' = δv
  δv' = -[f^n ×] ψ - C δb_a - 2[ω_ie ×] δv
  ψ'  = -[ω_ie ×] ψ - C δb_g
  δb' = -δb/τ + w_b          (first-order Gauss-Markov bias instability)
with white noise from the angle and velocity random walks. The covariance is propagated at
`filter_rate_hz` with Φ = exp(F Δt) (second order); the only measurements an IMU-alone filter has
are zero-velocity updates while the sled is known to stand still (t < `stationary_until_s`), which
estimate the tilt and the accelerometer biases before release. After release the filter runs
open loop, as in the paper (whose IMU position diverges as the sled slows), unless an aiding source
is given: `aid(t_now, t_hist, C_hist, p_hist, P)` is called at the first filter epoch at or after
each of `aid_times` with the propagated history so far (R_mrf_imu, IMU position in the MRF) and the
covariance, and returns (H, z, R, diagnostics) — a linear measurement z = H δx + ν, ν ~ N(0, R), of
the error state — or (None, None, None, diagnostics); the LIDAR-aided filter (pipeline/lidar_nav.py)
is such a source. Updates use the Joseph form.

Stochastic cloning (Roumeliotis & Burdick, "Stochastic cloning: a generalized framework for
processing relative state measurements", ICRA 2002; the sliding window of Mourikis & Roumeliotis'
MSCKF, ICRA 2007): a source with `max_clones` > 0 is called as `aid(t_now, t_hist, C_hist, p_hist, P,
clones)` and may return a fifth value, True, to have the filter clone the pose-and-velocity error
[δp, δv, ψ] of that epoch (after its update) into the state. The state is then the 15 error states
followed by 9 per clone (oldest first, at most `max_clones`, the oldest dropped); a clone is constant
(Φ = I, no process noise) but keeps its cross-covariance with the current error, so a measurement of
the DIFFERENCE between the current pose and a past one (a scan-to-map registration) is H = [H_now,
H_clone...] over the augmented state (the clones follow the 15 error states, or the 24 with
`accel_matrix`: a source finds where as P.shape[0] - 9 len(clones)), and corrects the past epoch's estimate too. `clones` is a tuple of
`Clone` (its key, epoch, the current estimate p, v, C of that epoch and the prior estimate p0, v0, C0
it was cloned from), the order of the augmented state.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.pipeline.config import NavigationConfig
from hdtsim.pipeline.strapdown import EARTH_RATE_RAD_S, integrate

DEG_PER_H = np.pi / 180.0 / 3600.0
UG = 9.80665e-6


@dataclass(frozen=True)
class NavResult:
    """T_mrf_imu at the output times, with velocity, bias estimates and the covariance diagonal."""

    t: np.ndarray
    position_m: np.ndarray
    rotation: Rotation  # R_mrf_imu
    velocity_m_s: np.ndarray
    gyro_bias_rad_s: np.ndarray  # (3,) final estimate
    accel_bias_m_s2: np.ndarray
    sigma: np.ndarray  # (M, 15) one-sigma of the error state at the filter epochs
    sigma_t: np.ndarray
    aiding: tuple = ()  # the aiding source's diagnostics, one per aid time handled


@dataclass(frozen=True)
class Clone:
    """A cloned epoch: its estimate now (p, v, C: corrected by every update since) and the prior estimate
    it was cloned from (p0, v0, C0: the propagated state at that epoch before its own update)."""

    key: int
    t: float
    p: np.ndarray
    v: np.ndarray
    C: np.ndarray
    p0: np.ndarray
    v0: np.ndarray
    C0: np.ndarray


N_CLONE = 9  # δp, δv, ψ of a cloned epoch


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0.0]])


def earth_rate_mrf(R_ecef_mrf: np.ndarray, rate_rad_s: float = EARTH_RATE_RAD_S) -> np.ndarray:
    return np.asarray(R_ecef_mrf).T @ np.array([0.0, 0.0, rate_rad_s])


def _kalman_update(P: np.ndarray, H: np.ndarray, z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Error-state update (Joseph form): returns δx and the updated covariance."""
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    dx = K @ z
    IKH = np.eye(P.shape[0]) - K @ H
    return dx, IKH @ P @ IKH.T + K @ R @ K.T


def _add_clone(P: np.ndarray) -> np.ndarray:
    """The covariance with a clone of the current [δp, δv, ψ] (the first 9 error states) appended."""
    n = P.shape[0]
    out = np.empty((n + N_CLONE, n + N_CLONE))
    out[:n, :n] = P
    out[:n, n:] = P[:, :N_CLONE]
    out[n:, :n] = P[:N_CLONE, :]
    out[n:, n:] = P[:N_CLONE, :N_CLONE]
    return out


def navigate(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray, T_mrf_imu0: Pose, v0_m_s: np.ndarray,
             T_ecef_mrf: Pose, cfg: NavigationConfig = NavigationConfig(),
             earth_rate_rad_s: float = EARTH_RATE_RAD_S, aid=None, aid_times=None,
             accel_matrix: bool = False) -> NavResult:
    """Navigate from records ending at times t (the initial state holds at t[0] - Δt[0]); with `aid`
    and `aid_times`, aided by its measurements (module docstring). With `accel_matrix` the error state
    has 9 more states after the 15: the accelerometers' error matrix E (measured f = (I + E) f_true + b,
    row-major; prior σ: scale factor on the diagonal, misalignment off it), δv' gains -C (E f_b), and the
    estimate corrects the increments (dv - Ê dv) before the strapdown."""
    t = np.asarray(t, float)
    dth = np.ascontiguousarray(dtheta, float)
    dv = np.ascontiguousarray(dvel, float)
    N = len(t)
    if N < 2:
        raise ValueError("navigation needs at least 2 IMU records")
    dts = np.diff(t)
    dt = np.concatenate([[dts[0]], dts])
    R_em = T_ecef_mrf.rotation.as_matrix()
    t_em = np.asarray(T_ecef_mrf.translation_m, float)
    w_ie = earth_rate_mrf(R_em, earth_rate_rad_s)

    # filter noise model
    q_arw = (cfg.gyro_arw_deg_per_sqrt_h * np.pi / 180.0 / 60.0) ** 2  # rad^2/s
    q_vrw = (cfg.accel_vrw_ug_per_sqrt_hz * UG) ** 2  # (m/s^2)^2/Hz = (m/s)^2/s
    tau = cfg.bias_correlation_time_s
    q_bg = 2 * (cfg.gyro_bias_instability_deg_per_h * DEG_PER_H) ** 2 / tau
    q_ba = 2 * (cfg.accel_bias_instability_ug * UG) ** 2 / tau
    sig_E = np.where(np.eye(3, dtype=bool), cfg.accel_scale_factor_ppm * 1e-6, cfg.accel_misalignment_mrad * 1e-3).ravel()
    P = np.diag(np.concatenate([
        np.full(3, cfg.initial_position_sigma_m ** 2), np.full(3, cfg.initial_velocity_sigma_m_s ** 2),
        np.full(3, (cfg.initial_attitude_sigma_mrad * 1e-3) ** 2),
        np.full(3, (cfg.gyro_bias_deg_per_h * DEG_PER_H) ** 2), np.full(3, (cfg.accel_bias_ug * UG) ** 2)]
        + ([sig_E ** 2] if accel_matrix else [])))
    NE = P.shape[0]  # error states before the clones (15, or 24 with the accelerometer error matrix)
    E_a = np.zeros((3, 3))

    step = max(1, int(round(1.0 / (cfg.filter_rate_hz * np.median(dt)))))
    C = T_mrf_imu0.rotation.as_matrix()
    v = np.asarray(v0_m_s, float).copy()
    p = np.asarray(T_mrf_imu0.translation_m, float).copy()
    bg = np.zeros(3)
    ba = np.zeros(3)
    pth = np.zeros(3)
    pdv = np.zeros(3)
    Cs = np.empty((N, 3, 3))
    vs = np.empty((N, 3))
    ps = np.empty((N, 3))
    sig, sig_t = [], []
    I3 = np.eye(3)
    aid_times = np.sort(np.asarray([] if aid is None or aid_times is None else aid_times, float))
    next_aid = 0
    aid_diag = []
    max_clones = int(getattr(aid, "max_clones", 0) or 0)
    clones: list[Clone] = []
    for k0 in range(0, N, step):
        k1 = min(N, k0 + step)
        C_start = C
        dv_blk = dv[k0:k1] - dv[k0:k1] @ E_a.T if accel_matrix else dv[k0:k1]
        Ck, vk, pk, fk, pth, pdv = integrate(C, v, p, dth[k0:k1], dv_blk, dt[k0:k1], bg, ba, w_ie,
                                            R_em, t_em, pth, pdv)
        C, v, p = Ck[-1], vk[-1], pk[-1]
        h = float(dt[k0:k1].sum())
        # covariance propagation over the block with the mean specific force and attitude
        fn = fk.mean(axis=0)
        Cm = 0.5 * (C_start + C)
        F = np.zeros((NE, NE))
        F[0:3, 3:6] = I3
        F[3:6, 3:6] = -2 * _skew(w_ie)
        F[3:6, 6:9] = -_skew(fn)
        F[3:6, 12:15] = -Cm
        F[6:9, 6:9] = -_skew(w_ie)
        F[6:9, 9:12] = -Cm
        F[9:12, 9:12] = -I3 / tau
        F[12:15, 12:15] = -I3 / tau
        if accel_matrix:  # δv' = -C (E f_b), f_b the body specific force
            F[3:6, 15:24] = -Cm @ np.kron(I3, (Cm.T @ fn)[None, :])
        Phi = np.eye(NE) + F * h + F @ F * (h * h / 2)
        Q = np.zeros((NE, NE))
        Q[3:6, 3:6] = q_vrw * h * I3
        Q[6:9, 6:9] = q_arw * h * I3
        Q[9:12, 9:12] = q_bg * h * I3
        Q[12:15, 12:15] = q_ba * h * I3
        P[:NE, :NE] = Phi @ P[:NE, :NE] @ Phi.T + Q
        if clones:  # a clone is constant: only its correlation with the current error propagates
            P[:NE, NE:] = Phi @ P[:NE, NE:]
            P[NE:, :NE] = P[:NE, NE:].T
        updates = []
        # zero-velocity update while the sled stands still
        if cfg.stationary_until_s is not None and t[k1 - 1] < cfg.stationary_until_s:
            H = np.zeros((3, P.shape[0]))
            H[:, 3:6] = I3
            updates.append((H, -v, cfg.zupt_sigma_m_s ** 2 * I3))
        Cs[k0:k1], vs[k0:k1], ps[k0:k1] = Ck, vk, pk
        clone_keys = []
        while next_aid < len(aid_times) and aid_times[next_aid] <= t[k1 - 1]:
            out = (aid(t[k1 - 1], t[:k1], Cs[:k1], ps[:k1], P, tuple(clones)) if max_clones
                   else aid(t[k1 - 1], t[:k1], Cs[:k1], ps[:k1], P))
            H, z, R, diag = out[:4]
            aid_diag.append(diag)
            if max_clones and len(out) > 4 and out[4]:
                clone_keys.append(next_aid)
            next_aid += 1
            if H is not None:
                updates.append((H, z, R))
        prior = (p.copy(), v.copy(), C.copy())
        for H, z, R in updates:
            dx, P = _kalman_update(P, H, z, R)
            p = p + dx[0:3]
            v = v + dx[3:6]
            C = Rotation.from_rotvec(dx[6:9]).as_matrix() @ C
            bg = bg + dx[9:12]
            ba = ba + dx[12:15]
            if accel_matrix:
                E_a = E_a + dx[15:24].reshape(3, 3)
            for i, cl in enumerate(clones):  # a past epoch's estimate corrected by the relative measurement
                d = dx[NE + N_CLONE * i:NE + N_CLONE * (i + 1)]
                clones[i] = Clone(cl.key, cl.t, cl.p + d[0:3], cl.v + d[3:6],
                                  Rotation.from_rotvec(d[6:9]).as_matrix() @ cl.C, cl.p0, cl.v0, cl.C0)
        if updates:
            Cs[k1 - 1], vs[k1 - 1], ps[k1 - 1] = C, v, p
        for key in clone_keys[-1:]:  # clone this epoch's [δp, δv, ψ] (after its update)
            P = _add_clone(P)
            clones.append(Clone(key, float(t[k1 - 1]), p.copy(), v.copy(), C.copy(), *prior))
            while len(clones) > max_clones:
                clones.pop(0)
                P = np.delete(np.delete(P, np.s_[NE:NE + N_CLONE], axis=0), np.s_[NE:NE + N_CLONE], axis=1)
        sig.append(np.sqrt(np.diag(P)[:15]))
        sig_t.append(t[k1 - 1])
    # output decimation
    out_step = max(1, int(round(1.0 / (cfg.output_rate_hz * np.median(dt)))))
    idx = np.arange(out_step - 1, N, out_step)
    if idx[-1] != N - 1:
        idx = np.append(idx, N - 1)
    t0 = t[0] - dt[0]
    t_out = np.concatenate([[t0], t[idx]])
    R_out = Rotation.from_matrix(np.concatenate([T_mrf_imu0.rotation.as_matrix()[None], Cs[idx]]))
    p_out = np.vstack([np.asarray(T_mrf_imu0.translation_m, float)[None], ps[idx]])
    v_out = np.vstack([np.asarray(v0_m_s, float)[None], vs[idx]])
    return NavResult(t_out, p_out, R_out, v_out, bg, ba, np.array(sig), np.array(sig_t), tuple(aid_diag))
