"""Received power, full waveforms on a range-bin grid, and echo detection (docs/lidar.md).

Power of sub-ray i (extended Lambertian target filling the sub-ray's cell; the illuminated area
cancels, so no cross-section model is needed):

    P_i = P_t w_i rho_i cos(a_i) (pi D_r^2 / 4) eta exp(-2 sigma_atm R_i) / (pi R_i^2)

The transmitted pulse is Gaussian in time, FWHM tau; in range (two-way) its standard deviation is
s_r = c tau / (2 * 2 sqrt(2 ln 2)). The waveform of a pulse is the sum of the pulse shape placed at
every sub-ray's range, sampled on an absolute range grid of bin_m = c bin_ns / 2:

    W(r_k) = sum_i P_i exp(-(r_k - R_i)^2 / (2 s_r^2)) + n_k,    n_k ~ N(0, noise^2)

Only the support of each pulse's echoes is stored: its sub-ray ranges, sorted, are split into
segments wherever the next echo's support starts after every earlier one ended (each support is
its box widened by pad = 4 s_r); each segment
is a window [first - pad, last + pad] on the grid, and all segments of a batch are concatenated
into one flat buffer (no per-pulse Python loop).

Detection: a bin is an echo if W exceeds the threshold and is the maximum within +-FWHM/2 (non-
maximum suppression); its amplitude A by the three-point Gaussian (log-parabola) interpolation.
Timing (cfg.timing, docs/lidar.md "Echo timing"): peak = the log-parabola vertex; cfd = the rising
edge's crossing r_c of f A, range r_c + s_r sqrt(-2 ln f); leading_edge = the crossing r_c of the
threshold T, range r_c + s_r sqrt(2 ln(A / T)) (walk corrected). Each is exact for an isolated
Gaussian echo (the crossing from the log-parabola through the three bins around it).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdtsim.lidarsim.config import RadiometryConfig, WaveformConfig

C_M_S = 299_792_458.0
PROMINENCE_FRACTION = 0.1
BOX_AS_GAUSSIAN = 0.5  # box widths below this many pulse sigmas are sampled as a wider Gaussian
PAD_SIGMAS = 4.0  # each echo is sampled out to this many pulse sigmas beyond its box
DROP_NOISE_SIGMAS = 8.0  # a segment peaking below threshold - 8 noise sigma is not sampled (P ~ 1e-15 per bin)
FWHM_PER_SIGMA = 2.0 * np.sqrt(2.0 * np.log(2.0))
TIMING_CODE = {"peak": 0, "cfd": 1, "leading_edge": 2}

MAX_EXTENT_M = 200.0  # cap of a sub-ray cell's range extent (grazing incidence)


def range_sigma_m(cfg: WaveformConfig) -> float:
    return C_M_S * cfg.pulse_fwhm_ns * 1e-9 / FWHM_PER_SIGMA / 2.0


def bin_m(cfg: WaveformConfig) -> float:
    return C_M_S * cfg.bin_ns * 1e-9 / 2.0


def received_power_w(weight: np.ndarray, reflectance: np.ndarray, cos_incidence: np.ndarray,
                     range_m: np.ndarray, cfg: RadiometryConfig) -> np.ndarray:
    """The lidar equation per sub-ray (0 where range is not finite)."""
    R = np.asarray(range_m, float)
    ok = np.isfinite(R) & (R > 0)
    Rs = np.where(ok, R, 1.0)
    area = np.pi * cfg.receiver_aperture_diameter_m ** 2 / 4
    atm = np.exp(-2.0 * cfg.atmosphere_extinction_per_km * 1e-3 * Rs)
    p = cfg.peak_power_w * weight * reflectance * cos_incidence * area * cfg.system_efficiency * atm / (np.pi * Rs ** 2)
    return np.where(ok, p, 0.0)


@dataclass(frozen=True)
class Waveforms:
    """The flat waveform buffer of a batch of pulses and its segments."""

    samples_w: np.ndarray  # (L,) float64
    seg_pulse: np.ndarray  # (G,) row (pulse position in the batch) of each segment
    seg_offset: np.ndarray  # (G,) start of each segment in samples_w
    seg_bin0: np.ndarray  # (G,) absolute range-bin index of the segment's first sample
    seg_len: np.ndarray  # (G,)
    sub_row: np.ndarray  # (M,) pulse row of each contributing sub-ray (sorted by row, range)
    sub_seg: np.ndarray  # (M,) segment of each contributing sub-ray
    sub_index: np.ndarray  # (M,) flat index (row * N + j) of each contributing sub-ray
    bin_m: float
    sigma_m: float
    seg_sub0: np.ndarray | None = None  # (G+1,) first sub-ray (in sub_index) of each segment


def cell_range_extent_m(range_m: np.ndarray, cos_incidence: np.ndarray, cell_width_rad: np.ndarray,
                        max_extent_m: float = MAX_EXTENT_M) -> np.ndarray:
    """Range extent of a sub-ray's cell on a locally planar surface: R tan(a) * cell width (a: the
    incidence angle; the range grows by R tan(a) per radian across the footprint)."""
    c = np.clip(np.asarray(cos_incidence, float), 1e-3, 1.0)
    R = np.where(np.isfinite(range_m), range_m, 0.0)
    return np.minimum(R * np.sqrt(1.0 - c * c) / c * cell_width_rad, max_extent_m)


def sampling_floors_w(cfg: WaveformConfig) -> tuple[float, float]:
    """(floor, drop) in W: a sub-ray whose spread echo peaks below `floor` (1 % of the noise, or 1e-3
    of the threshold without noise) cannot change a detection and is not sampled; a segment whose
    summed sub-ray peaks stay below `drop` (threshold - DROP_NOISE_SIGMAS noise) cannot be detected."""
    floor_w = 0.01 * cfg.noise_power_w if cfg.noise_power_w > 0 else 1e-3 * cfg.threshold_w
    drop_w = max(cfg.threshold_w - DROP_NOISE_SIGMAS * cfg.noise_power_w, 0.0)
    return floor_w, drop_w


def peak_windows_bins(cfg: WaveformConfig) -> tuple[int, int]:
    """(half, wlen_half) in bins: non-maximum suppression within +-FWHM/2, prominence window +-8 FWHM."""
    return max(int(round(cfg.pulse_fwhm_ns / 2 / cfg.bin_ns)), 1), int(np.ceil(8 * cfg.pulse_fwhm_ns / cfg.bin_ns))


def build_waveforms(range_m: np.ndarray, power_w: np.ndarray, cfg: WaveformConfig,
                    extent_m: np.ndarray | None = None, skip_undetectable: bool = False) -> Waveforms:
    """range_m, power_w, extent_m: (P, N) per sub-ray; a sub-ray contributes where power > 0 and
    its range is finite. Each sub-ray's echo is the pulse convolved with a box of its cell's range
    extent a (uniform echo density over the cell's range interval, the linear-slope model):

        h(r) = P s sqrt(2 pi) / a * [Phi((r - R + a/2) / s) - Phi((r - R - a/2) / s)]

    which is P exp(-(r - R)^2 / 2 s^2) for a -> 0 and keeps the echo energy for any a.
    Each echo is evaluated only over its own support (a compiled loop per sub-ray, parallel over segments; the erf terms
    only within 6 s of the box edges, from a lattice table of Phi and phi, +-1 beyond), so the cost is O(support) per contributing
    sub-ray with no temporaries. With skip_undetectable (the scan loop), a segment whose summed
    sub-ray peaks stay below `threshold - DROP_NOISE_SIGMAS noise` (exactly `threshold` without noise)
    cannot give a detection and is not sampled (nor given noise). Noise is not added here."""
    from hdtsim.lidarsim._kernels import edge_lattice, plan_segments, sample_echoes

    P, N = range_m.shape
    sig, bm = range_sigma_m(cfg), bin_m(cfg)
    pad = PAD_SIGMAS * sig
    rng = np.ascontiguousarray(range_m, dtype=float)
    pw = np.ascontiguousarray(power_w, dtype=float)
    ext = np.zeros_like(rng) if extent_m is None else np.ascontiguousarray(np.broadcast_to(extent_m, rng.shape),
                                                                           dtype=float)
    floor_w, drop_w = sampling_floors_w(cfg)
    if not skip_undetectable:
        drop_w = -1.0
    sub_index, sub_row, sub_seg, seg_pulse, seg_bin0, seg_len, seg_sub0 = plan_segments(
        rng, pw, ext, sig, pad, bm, floor_w, drop_w)
    ng = len(seg_len)
    seg_off = np.zeros(ng, np.int64)
    if ng:
        np.cumsum(seg_len[:-1], out=seg_off[1:])
    L = int(seg_len.sum())
    w = sample_echoes(rng.ravel(), pw.ravel(), ext.ravel(), sub_index, seg_sub0, seg_off, seg_bin0, seg_len, L,
                      sig, pad, bm, BOX_AS_GAUSSIAN, *edge_lattice(bm / sig))
    return Waveforms(samples_w=w, seg_pulse=seg_pulse, seg_offset=seg_off, seg_bin0=seg_bin0, seg_len=seg_len,
                     sub_row=sub_row, sub_seg=sub_seg, sub_index=sub_index, bin_m=bm, sigma_m=sig,
                     seg_sub0=seg_sub0)


def add_noise(wf: Waveforms, noise: np.ndarray) -> Waveforms:
    from dataclasses import replace

    return replace(wf, samples_w=wf.samples_w + noise)


@dataclass(frozen=True)
class Echoes:
    row: np.ndarray  # (E,) pulse row in the batch, sorted by row then range
    range_m: np.ndarray  # (E,)
    amplitude_w: np.ndarray  # (E,) interpolated peak of the waveform
    seg: np.ndarray  # (E,) segment


def detect(wf: Waveforms, cfg: WaveformConfig) -> Echoes:
    """Threshold, non-maximum suppression within +-FWHM/2 and prominence >= max(3 noise sigma, 10 %
    of the height) inside each segment (ripple on a smeared echo is not a second return), then the
    three-point Gaussian (log-parabola) interpolation of amplitude and the range by cfg.timing."""
    from hdtsim.lidarsim._kernels import find_peaks

    if len(wf.samples_w) == 0:
        z = np.zeros(0, np.int64)
        return Echoes(z, np.zeros(0), np.zeros(0), z)
    half, wlen_half = peak_windows_bins(cfg)
    row, rng, amp, seg, n = find_peaks(wf.samples_w, wf.seg_offset, wf.seg_len, wf.seg_bin0, wf.seg_pulse,
                                       cfg.threshold_w, half, wlen_half, cfg.noise_power_w, PROMINENCE_FRACTION,
                                       wf.bin_m, TIMING_CODE[cfg.timing], cfg.cfd_fraction, wf.sigma_m)
    return Echoes(row=row[:n].copy(), range_m=rng[:n].copy(), amplitude_w=amp[:n].copy(), seg=seg[:n].copy())


@dataclass(frozen=True)
class Returns:
    row: np.ndarray  # (R,) pulse row
    echo: np.ndarray  # (R,) index into Echoes
    return_number: np.ndarray  # (R,) 1-based rank in range among the pulse's detected echoes
    number_of_returns: np.ndarray  # (R,)


def select_returns(ech: Echoes, cfg: WaveformConfig) -> Returns:
    """Apply the range gate, then the recording mode; echoes are sorted by (row, range)."""
    keep = (ech.range_m >= cfg.min_range_m) & (ech.range_m <= cfg.max_range_m)
    e = np.flatnonzero(keep)
    row = ech.row[e]
    if len(e) == 0:
        z = np.zeros(0, np.int64)
        return Returns(z, z, z, z)
    first = np.ones(len(e), bool)
    first[1:] = row[1:] != row[:-1]
    start = np.flatnonzero(first)
    grp = np.cumsum(first) - 1
    rank = np.arange(len(e)) - start[grp]
    count = np.diff(np.append(start, len(e)))[grp]
    count_c = np.minimum(count, cfg.max_returns)
    if cfg.mode == "all":
        sel = rank < cfg.max_returns
    elif cfg.mode == "first":
        sel = rank == 0
    elif cfg.mode == "last":
        sel = rank == count - 1
    else:  # strongest: the first of the maxima
        amp = ech.amplitude_w[e]
        gmax = np.maximum.reduceat(amp, start)[grp]
        is_max = amp == gmax
        cum = np.cumsum(is_max)
        before = np.concatenate([[0], cum])[start][grp]
        sel = is_max & (cum - before == 1)
    return Returns(row=row[sel], echo=e[sel], return_number=(rank[sel] + 1), number_of_returns=count[sel]
                   if cfg.mode != "all" else count_c[sel])
