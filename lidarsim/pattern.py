"""The raster scan pattern: which pulse fires when, and where the mirrors are commanded.

The laser fires continuously at the PRF; the fast (azimuth) mirror sweeps one line of
`samples_per_line` pulses and retraces during the rest of the line period; the slow (elevation)
mirror steps one line per line period, top line first, and retraces after the frame. Pulse times
therefore lie on the PRF clock:

    t = t0 + (f * slots_per_frame + l * slots_per_line + s) / prf
    slots_per_line = line_period_s * prf,  slots_per_frame = lines * slots_per_line + retrace * prf

Commanded angles (rad), sample s of line l (bidirectional: odd lines sweep back):
    az = center_az + (-fov_az / 2 + (s + 1/2) fov_az / samples)
    el = center_el + (+fov_el / 2 - (l + 1/2) fov_el / lines)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdtsim.lidarsim.config import ScanConfig


@dataclass(frozen=True)
class ScanPulses:
    pulse: np.ndarray  # (P,) int64 sequence number of the recorded pulse since the scan start
    t: np.ndarray  # (P,) float64 fire time [s]
    frame: np.ndarray  # (P,) int32
    line: np.ndarray  # (P,) int32
    sample: np.ndarray  # (P,) int32
    az_cmd_rad: np.ndarray  # (P,)
    el_cmd_rad: np.ndarray  # (P,)

    def __len__(self) -> int:
        return len(self.t)

    def take(self, idx) -> "ScanPulses":
        return ScanPulses(*(getattr(self, f)[idx] for f in
                            ("pulse", "t", "frame", "line", "sample", "az_cmd_rad", "el_cmd_rad")))

    def frame_starts(self) -> tuple[np.ndarray, np.ndarray]:
        """(frames, index of each frame's first pulse); ValueError unless the frames ascend, each
        contiguous (pulses sorted by time)."""
        if len(self.frame) > 1 and np.any(np.diff(self.frame) < 0):
            raise ValueError("pulses: frame numbers must ascend (pulses sorted by time, each frame contiguous)")
        return np.unique(self.frame, return_index=True)


def slots(cfg: ScanConfig) -> tuple[int, int]:
    per_line = int(round(cfg.line_period_s * cfg.prf_hz))
    per_frame = cfg.lines_per_frame * per_line + int(round(cfg.frame_retrace_s * cfg.prf_hz))
    return per_line, per_frame


def frame_period_s(cfg: ScanConfig) -> float:
    return slots(cfg)[1] / cfg.prf_hz


def commanded_angles(cfg: ScanConfig, line: np.ndarray, sample: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ns, nl = cfg.samples_per_line, cfg.lines_per_frame
    s = np.asarray(sample)
    if cfg.direction == "bidirectional":
        s = np.where(np.asarray(line) % 2 == 1, ns - 1 - s, s)
    fa, fe = np.deg2rad(cfg.fov_az_deg), np.deg2rad(cfg.fov_el_deg)
    az = np.deg2rad(cfg.center_az_deg) + (-fa / 2 + (s + 0.5) * fa / ns)
    el = np.deg2rad(cfg.center_el_deg) + (fe / 2 - (np.asarray(line) + 0.5) * fe / nl)
    return az.astype(float), el.astype(float)


def scan_pulses(cfg: ScanConfig, t_start_s: float, t_stop_s: float) -> ScanPulses:
    """Every recorded pulse fired in [t_start_s, t_stop_s), frames starting at t_start_s."""
    per_line, per_frame = slots(cfg)
    ns, nl = cfg.samples_per_line, cfg.lines_per_frame
    span = max(t_stop_s - t_start_s, 0.0)
    n_frames = int(np.ceil(span * cfg.prf_hz / per_frame)) if span > 0 else 0
    f, l, s = np.meshgrid(np.arange(n_frames), np.arange(nl), np.arange(ns), indexing="ij")
    f, l, s = f.ravel(), l.ravel(), s.ravel()
    slot = f.astype(np.int64) * per_frame + l * per_line + s
    t = t_start_s + slot / cfg.prf_hz
    keep = t < t_stop_s
    f, l, s, t = f[keep], l[keep], s[keep], t[keep]
    az, el = commanded_angles(cfg, l, s)
    pulse = (f.astype(np.int64) * nl + l) * ns + s
    return ScanPulses(pulse=pulse, t=t, frame=f.astype(np.int32), line=l.astype(np.int32),
                      sample=s.astype(np.int32), az_cmd_rad=az, el_cmd_rad=el)


@dataclass(frozen=True)
class PulseSchedule:
    """The pulses of `scan_pulses(cfg, t_start_s, t_stop_s)` without holding them (44 B a pulse):
    `take(slice(lo, hi))` builds pulses [lo, hi) with the same expressions, element by element, so
    every value is scan_pulses' (tests/test_lidar_stream.py); `frame_starts()` as ScanPulses'. A scan
    then holds one batch of its schedule at a time."""

    cfg: ScanConfig
    t_start_s: float
    n: int  # pulses kept: those fired before t_stop_s (a prefix of the raster order)
    n_frames: int  # frames with at least one kept pulse

    def __len__(self) -> int:
        return self.n

    def frame_starts(self) -> tuple[np.ndarray, np.ndarray]:
        per = self.cfg.samples_per_line * self.cfg.lines_per_frame
        f = np.arange(self.n_frames, dtype=np.int32)
        return f, f.astype(np.int64) * per

    def take(self, idx: slice) -> ScanPulses:
        lo, hi, step = idx.indices(self.n)
        if step != 1:
            raise ValueError("a pulse schedule is taken in consecutive ranges")
        return _raster_pulses(self.cfg, self.t_start_s, np.arange(lo, max(lo, hi), dtype=np.int64))


def _raster_pulses(cfg: ScanConfig, t_start_s: float, i: np.ndarray) -> ScanPulses:
    """Pulses number i (raster order, frame by frame, line by line, sample by sample) as scan_pulses
    computes them: the same int64 slot, time, angles and pulse number (= i)."""
    per_line, per_frame = slots(cfg)
    ns, nl = cfg.samples_per_line, cfg.lines_per_frame
    f = i // (nl * ns)
    r = i - f * (nl * ns)
    l = r // ns
    s = r - l * ns
    slot = f * per_frame + l * per_line + s
    t = t_start_s + slot / cfg.prf_hz
    az, el = commanded_angles(cfg, l, s)
    pulse = (f * nl + l) * ns + s
    return ScanPulses(pulse=pulse, t=t, frame=f.astype(np.int32), line=l.astype(np.int32),
                      sample=s.astype(np.int32), az_cmd_rad=az, el_cmd_rad=el)


def pulse_schedule(cfg: ScanConfig, t_start_s: float, t_stop_s: float) -> PulseSchedule:
    """scan_pulses' pulses as a schedule. The kept pulses (t < t_stop_s) are a prefix of the raster
    order (t is non-decreasing in it, in floating point too), so only the last frame's times are
    evaluated (and the one before, should rounding leave the last frame empty)."""
    per_line, per_frame = slots(cfg)
    ppf = cfg.samples_per_line * cfg.lines_per_frame
    span = max(t_stop_s - t_start_s, 0.0)
    n_frames = int(np.ceil(span * cfg.prf_hz / per_frame)) if span > 0 else 0
    n = 0
    for f in range(n_frames - 1, -1, -1):
        t = _raster_pulses(cfg, t_start_s, np.arange(f * ppf, (f + 1) * ppf, dtype=np.int64)).t
        kept = int(np.count_nonzero(t < t_stop_s))
        if kept:  # the last frame with a kept pulse: every pulse before these is kept
            n = f * ppf + kept
            break
    return PulseSchedule(cfg, float(t_start_s), n, -(-n // ppf) if ppf else 0)
