"""The exact trajectory of the optical bench (frame B) in the MRF.

A `Trajectory` is a continuous, twice-differentiable representation of the bench's motion: a
quintic interpolating B-spline for the position of the bench origin (C4) and a cubic rotation
spline (scipy's `RotationSpline`, C2; sled.rotations evaluates it bit-identically, faster) for
R_mrf_bench. Everything derived from it (IMU increments, LDM ranges, LIDAR pulse poses, camera
poses) is computed from these splines, so the splines *are* the truth: their derivatives are exact,
not estimates.

`build_trajectory` makes the hdt1b-style run (release, rocket burn, coast through the measurement
window, water brake to rest) over the surveyed track with seeded track deviations, the quasi-static
pitch/yaw under thrust and braking, and the vibration the bench isolation lets through.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from scipy.interpolate import BSpline, CubicSpline, make_interp_spline
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from hdtsim.core.config import ConfigError
from hdtsim.core.frames import Pose
from hdtsim.sled.rotations import RotationSpline

_T_TOL = 1e-9


def _as_times(t) -> np.ndarray:
    return np.atleast_1d(np.asarray(t, dtype=np.float64))


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The bench pose p_mrf = R_mrf_bench p_bench + t_mrf_bench as a function of test time t (s).

    Every method takes a float64 array of times inside [t_start_s, t_end_s] and is vectorised.
    Angular velocity and acceleration are expressed in the bench frame (dR/dt = R [w]x)."""

    t_start_s: float
    t_end_s: float
    knots_s: np.ndarray  # the spline knots (sample times the splines interpolate)
    _pos: BSpline = field(repr=False)
    _vel: BSpline = field(repr=False)
    _acc: BSpline = field(repr=False)
    _rot: RotationSpline = field(repr=False)
    events: Mapping[str, float] = field(default_factory=dict)  # named instants of the run (s)

    # ------------------------------------------------------------------ construction
    @staticmethod
    def from_samples(t, positions_m, rotations: Rotation, events: Mapping[str, float] | None = None) -> "Trajectory":
        """Interpolate sampled poses of the bench (R_mrf_bench, t_mrf_bench) at strictly increasing
        times: a quintic spline through the positions, a C2 rotation spline through the rotations."""
        t = _as_times(t)
        P = np.asarray(positions_m, dtype=np.float64)
        if P.shape != (len(t), 3):
            raise ValueError(f"positions must be ({len(t)}, 3), got {P.shape}")
        if len(rotations) != len(t):
            raise ValueError(f"{len(rotations)} rotations for {len(t)} times")
        if len(t) < 6:
            raise ValueError("a trajectory needs at least 6 samples (quintic position spline)")
        if not np.all(np.diff(t) > 0):
            raise ValueError("sample times must be strictly increasing")
        pos = make_interp_spline(t, P, k=5)
        vel = pos.derivative(1)
        acc = pos.derivative(2)
        rot = RotationSpline(t, rotations)
        return Trajectory(float(t[0]), float(t[-1]), t.copy(), pos, vel, acc, rot, dict(events or {}))

    # ------------------------------------------------------------------ evaluation
    def _check(self, t) -> np.ndarray:
        t = _as_times(t)
        if t.size and (t.min() < self.t_start_s - _T_TOL or t.max() > self.t_end_s + _T_TOL):
            raise ValueError(f"times [{t.min():.6f}, {t.max():.6f}] s outside the trajectory "
                             f"[{self.t_start_s:.6f}, {self.t_end_s:.6f}] s")
        return np.clip(t, self.t_start_s, self.t_end_s)

    def position_m(self, t) -> np.ndarray:
        """t_mrf_bench(t), (N, 3)."""
        return self._pos(self._check(t))

    def velocity_m_s(self, t) -> np.ndarray:
        return self._vel(self._check(t))

    def acceleration_m_s2(self, t) -> np.ndarray:
        return self._acc(self._check(t))

    def speed_m_s(self, t) -> np.ndarray:
        return np.linalg.norm(self.velocity_m_s(t), axis=1)

    def rotation(self, t) -> Rotation:
        """R_mrf_bench(t): N rotations."""
        return self._rot(self._check(t))

    def angular_velocity_rad_s(self, t) -> np.ndarray:
        """Angular velocity of the bench relative to the MRF, in the bench frame, (N, 3)."""
        return np.atleast_2d(self._rot(self._check(t), 1))

    def angular_acceleration_rad_s2(self, t) -> np.ndarray:
        """Time derivative of `angular_velocity_rad_s` (bench frame), (N, 3)."""
        return np.atleast_2d(self._rot(self._check(t), 2))

    def pose(self, t) -> Pose:
        """A stack of N poses (R_mrf_bench, t_mrf_bench)."""
        t = self._check(t)
        return Pose(self._rot(t), self._pos(t))

    def sample_times(self, rate_hz: float, t0: float | None = None, t1: float | None = None) -> np.ndarray:
        """The times k / rate_hz (a grid through t = 0, as the GPS-disciplined clocks tick) in [t0, t1]."""
        t0 = self.t_start_s if t0 is None else t0
        t1 = self.t_end_s if t1 is None else t1
        k0 = int(np.ceil(t0 * rate_hz - 1e-9))
        k1 = int(np.floor(t1 * rate_hz + 1e-9))
        return np.arange(k0, k1 + 1, dtype=np.int64) / float(rate_hz)


# =========================================================================== along-track profile
def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _step_int1(u: np.ndarray, tau: float) -> np.ndarray:
    """int_{-inf}^{u} S(w / tau) dw (S: the quintic smoothstep)."""
    x = np.clip(u / tau, 0.0, 1.0)
    inside = tau * x ** 4 * (2.5 - 3.0 * x + x * x)
    return np.where(u > tau, 0.5 * tau + (u - tau), inside)


def _step_int2(u: np.ndarray, tau: float) -> np.ndarray:
    """The second integral of S(w / tau)."""
    x = np.clip(u / tau, 0.0, 1.0)
    inside = tau * tau * x ** 5 * (0.5 - 0.5 * x + x * x / 7.0)
    d = u - tau
    return np.where(u > tau, tau * tau / 7.0 + 0.5 * tau * d + 0.5 * d * d, inside)


@dataclass(frozen=True)
class _Pulse:
    """amplitude * (S((t - t0)/tau) - S((t - t1 + tau)/tau)): rises over [t0, t0+tau], falls over [t1-tau, t1]."""

    amplitude: float
    t0: float
    t1: float
    tau: float

    def a(self, t):
        return self.amplitude * (_smoothstep((t - self.t0) / self.tau) - _smoothstep((t - self.t1 + self.tau) / self.tau))

    def v(self, t):
        return self.amplitude * (_step_int1(t - self.t0, self.tau) - _step_int1(t - self.t1 + self.tau, self.tau))

    def s(self, t):
        return self.amplitude * (_step_int2(t - self.t0, self.tau) - _step_int2(t - self.t1 + self.tau, self.tau))


@dataclass(frozen=True)
class AlongTrackProfile:
    """s(t), v(t), a(t) along the track in closed form (sum of smooth pulses), and the run's events."""

    z0_m: float
    pulses: tuple[_Pulse, ...]
    events: Mapping[str, float]

    def s(self, t):
        t = _as_times(t)
        return self.z0_m + sum(p.s(t) for p in self.pulses)

    def v(self, t):
        t = _as_times(t)
        return sum(p.v(t) for p in self.pulses)

    def a(self, t):
        t = _as_times(t)
        return sum(p.a(t) for p in self.pulses)


def build_profile(profile, z_target_m: float, track_length_m: float) -> AlongTrackProfile:
    """The along-track profile from `sled.profile`, with the brake timed to stop the sled exactly."""
    pc = profile
    tau = pc.edge_s
    t_burn = pc.peak_speed_m_s / pc.burn_accel_m_s2 + tau  # pulse area = a (t1 - t0 - tau)
    burn = _Pulse(pc.burn_accel_m_s2, 0.0, t_burn, tau)
    far = 1e9
    coast_open = _Pulse(-pc.coast_decel_m_s2, t_burn - tau, far, tau)
    z_brake = z_target_m + pc.brake_start_after_target_m
    if z_brake <= pc.start_z_m:
        raise ConfigError([("sled.profile.brake_start_after_target_m", "the brake would start behind the start position")])

    def s_open(t):
        return float(pc.start_z_m + burn.s(np.array([t]))[0] + coast_open.s(np.array([t]))[0])

    def v_open(t):
        return float(burn.v(np.array([t]))[0] + coast_open.v(np.array([t]))[0])

    # the coasting sled must reach the brake point before drag stops it
    t_stall = t_burn + v_open(t_burn) / max(pc.coast_decel_m_s2, 1e-12)
    t_hi = min(t_stall, 1e6)
    if s_open(t_hi) < z_brake:
        raise ConfigError([("sled.profile.coast_decel_m_s2",
                            f"the coasting sled stops at z = {s_open(t_hi):.1f} m, before the brake point "
                            f"z = {z_brake:.1f} m")])
    t_brake = brentq(lambda t: s_open(t) - z_brake, 0.0, t_hi, xtol=1e-13, rtol=1e-15, maxiter=500)
    v_brake = v_open(t_brake)
    coast = _Pulse(-pc.coast_decel_m_s2, t_burn - tau, t_brake + tau, tau)
    dv_left = v_brake - pc.coast_decel_m_s2 * tau / 2.0
    duration = tau + dv_left / pc.brake_decel_m_s2
    brake = _Pulse(-pc.brake_decel_m_s2, t_brake, t_brake + duration, tau)
    t_rest = t_brake + duration
    prof0 = AlongTrackProfile(pc.start_z_m, (burn, coast, brake), {})
    z_rest = float(prof0.s(t_rest)[0])
    if z_rest > track_length_m - 1.0:
        raise ConfigError([("sled.profile.brake_decel_m_s2",
                            f"the sled would come to rest at z = {z_rest:.1f} m, beyond the track's end "
                            f"({track_length_m:.1f} m, less 1 m); brake harder or earlier")])

    def t_at(z):
        if z <= pc.start_z_m:
            return 0.0
        return brentq(lambda t: float(prof0.s(t)[0]) - z, 0.0, t_rest, xtol=1e-12, maxiter=500)

    z_w0 = z_target_m - pc.window_before_target_m
    if z_w0 < pc.start_z_m:
        raise ConfigError([("sled.profile.window_before_target_m",
                            f"the window would open at z = {z_w0:.1f} m, behind the start (z = {pc.start_z_m} m)")])
    events = {
        "release": 0.0,
        "burnout": t_burn,
        "window_start": t_at(z_w0),
        "target_pass": t_at(z_target_m),
        "window_end": t_at(min(z_target_m + pc.window_after_target_m, z_rest)),
        "brake_start": t_brake,
        "rest": t_rest,
    }
    return AlongTrackProfile(pc.start_z_m, (burn, coast, brake), events)


# =========================================================================== random smooth processes
def band_limited_noise(n: int, dt: float, rng: np.random.Generator, f_lo: float, f_hi: float) -> np.ndarray:
    """Unit-RMS Gaussian noise with a flat spectrum between f_lo and f_hi (FFT synthesis)."""
    white = rng.standard_normal(n)
    spec = np.fft.rfft(white)
    f = np.fft.rfftfreq(n, dt)
    spec[(f < f_lo) | (f > f_hi)] = 0.0
    x = np.fft.irfft(spec, n)
    rms = np.sqrt(np.mean(x * x))
    return x / rms if rms > 0 else x


def damped_mode_noise(n: int, dt: float, rng: np.random.Generator, f_n: float, zeta: float,
                      f_cut: float) -> np.ndarray:
    """Unit-RMS response of a damped mode (f_n, zeta) to white noise, band-limited at f_cut with a
    cosine taper (so the knot-sampled process is smooth)."""
    white = rng.standard_normal(n)
    spec = np.fft.rfft(white)
    f = np.fft.rfftfreq(n, dt)
    r = f / f_n
    H = 1.0 / (1.0 - r * r + 2j * zeta * r)
    taper = np.where(f <= f_cut, 1.0, np.where(f >= 1.5 * f_cut, 0.0,
                                                0.5 * (1 + np.cos(np.pi * (f - f_cut) / (0.5 * f_cut)))))
    spec = spec * H * taper
    spec[0] = 0.0
    x = np.fft.irfft(spec, n)
    rms = np.sqrt(np.mean(x * x))
    return x / rms if rms > 0 else x


# =========================================================================== the builder
def _product(p: Rotation, q: Rotation) -> Rotation:
    """p * q for two stacks of N rotations, the same to the last bit as scipy's `Rotation.__mul__`
    (tests/test_sled_trajectory.py): sled.rotations._compose_quat's operations in the same order
    (r_xyz = p_w q_xyz + q_w p_xyz + p_xyz x q_xyz, r_w = p_w q_w - p_x q_x - p_y q_y - p_z q_z),
    normalised by Rotation.from_quat as scipy's product is; numpy's elementwise float64 operations
    round each operation as the compiled loop does (no fused multiply-add, no reassociation)."""
    a, b = p.as_quat(), q.as_quat()
    if a.ndim != 2 or b.ndim != 2 or a.shape != b.shape:
        return p * q
    a0, a1, a2, a3 = a.T
    b0, b1, b2, b3 = b.T
    out = np.empty_like(a)
    out[:, 0] = a3 * b0 + b3 * a0 + (a1 * b2 - a2 * b1)
    out[:, 1] = a3 * b1 + b3 * a1 + (a2 * b0 - a0 * b2)
    out[:, 2] = a3 * b2 + b3 * a2 + (a0 * b1 - a1 * b0)
    out[:, 3] = a3 * b3 - a0 * b0 - a1 * b1 - a2 * b2
    return Rotation.from_quat(out)


def _track_frames(tangent: np.ndarray) -> Rotation:
    """R_mrf_track with z along the tangent, x = up x z (left), y = z x x."""
    z = tangent / np.linalg.norm(tangent, axis=1, keepdims=True)
    up = np.array([0.0, 1.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    return Rotation.from_matrix(np.stack([x, y, z], axis=2))


def build_trajectory(sled_cfg, target_truth, rng: np.random.Generator) -> Trajectory:
    """The exact bench trajectory of a run (pure: no file I/O).

    sled_cfg: sled.config.SledConfig; target_truth: targets.truth.TargetTruth (track markers, wall);
    rng: the run's "sled.trajectory" stream (track deviations, vibration)."""
    pc = sled_cfg.profile
    z_target = float(target_truth.t_mrf_wall_m[2])
    markers = np.asarray(target_truth.track_marker_mrf_m, float)
    track_length = float(markers[:, 2].max())
    prof = build_profile(pc, z_target, track_length)

    rate = sled_cfg.knot_rate_hz
    dt = 1.0 / rate
    k0 = -int(np.ceil(pc.pre_release_s * rate - 1e-9))
    k1 = int(np.ceil((prof.events["rest"] + pc.post_rest_s) * rate - 1e-9))
    t = np.arange(k0, k1 + 1, dtype=np.int64) / rate
    n = len(t)
    s = prof.s(t)
    v = prof.v(t)
    a = prof.a(t)

    # --- track: C2 spline through the surveyed markers plus seeded smooth deviations (x, y)
    order = np.argsort(markers[:, 2])
    mz = markers[order, 2]
    rail_xy = CubicSpline(mz, markers[order, :2], bc_type="natural", extrapolate=True)
    td = sled_cfg.track_deviation
    dz = td.min_wavelength_m / 8.0
    z_grid = np.arange(min(mz[0], s.min()) - td.max_wavelength_m, max(mz[-1], s.max()) + td.max_wavelength_m, dz)
    dev = np.column_stack([
        td.lateral_rms_mm * 1e-3 * band_limited_noise(len(z_grid), dz, rng, 1.0 / td.max_wavelength_m, 1.0 / td.min_wavelength_m),
        td.vertical_rms_mm * 1e-3 * band_limited_noise(len(z_grid), dz, rng, 1.0 / td.max_wavelength_m, 1.0 / td.min_wavelength_m),
    ])
    dev_spl = CubicSpline(z_grid, dev, bc_type="natural")
    rail = np.column_stack([rail_xy(s) + dev_spl(s), s])
    # the isolated bench follows the direction of the surveyed curve; the mm deviations move it
    tangent = np.column_stack([rail_xy(s, 1), np.ones(n)])
    R_track = _track_frames(tangent)

    # --- attitude: quasi-static pitch/yaw under the along-track acceleration, plus vibration
    att = sled_cfg.attitude
    pitch = att.pitch_per_accel_mrad_per_m_s2 * 1e-3 * a  # nose-up
    yaw = att.yaw_per_accel_mrad_per_m_s2 * 1e-3 * a
    envelope = np.abs(v) / att.vibration_reference_speed_m_s
    rot_vib = np.zeros((n, 3))
    for mode in att.rotation_modes:
        rot_vib[:, mode.axis] += mode.rms * 1e-3 * damped_mode_noise(n, dt, rng, mode.frequency_hz, mode.damping_ratio,
                                                                      att.vibration_cutoff_hz)
    trans_vib = np.zeros((n, 3))
    for mode in att.translation_modes:
        trans_vib[:, mode.axis] += mode.rms * 1e-3 * damped_mode_noise(n, dt, rng, mode.frequency_hz, mode.damping_ratio,
                                                                        att.vibration_cutoff_hz)
    rot_vib *= envelope[:, None]
    trans_vib *= envelope[:, None]
    # _product: scipy's Rotation product bit for bit, in numpy (three products of the knot stack by
    # Rotation.__mul__ were ~0.05 s of a scan's start-up; sled.rotations.compose, the same arithmetic
    # in numba, costs more than that here by loading its compiled kernel in the process)
    R_dyn = _product(Rotation.from_rotvec(np.column_stack([np.zeros(n), yaw, np.zeros(n)])),
                     Rotation.from_rotvec(np.column_stack([-pitch, np.zeros(n), np.zeros(n)])))
    R_mrf_bench = _product(_product(R_track, R_dyn), Rotation.from_rotvec(rot_vib))
    offset = np.array([0.0, sled_cfg.bench.height_above_rail_m, 0.0]) + trans_vib
    P = rail + R_track.apply(offset)

    return Trajectory.from_samples(t, P, R_mrf_bench, events=dict(prof.events))
