"""Received power, waveforms on a range-bin grid and echo detection: the model, its constants, and
the parameter structures of the compiled chain that implements it (lidarsim._fused.pulse_chain;
docs/lidar.md).

Power of sub-ray i (extended Lambertian target filling the sub-ray's cell; the illuminated area
cancels, so no cross-section model is needed):

    P_i = P_t w_i rho_i cos(a_i) (pi D_r^2 / 4) eta exp(-2 sigma_atm R_i) / (pi R_i^2)

The transmitted pulse is Gaussian in time, FWHM tau; in range (two-way) its standard deviation is
s_r = c tau / (2 * 2 sqrt(2 ln 2)). Each sub-ray's echo is the pulse convolved with a box of its
cell's range extent a (uniform echo density over the cell's range interval, the linear-slope model):

    h(r) = P s sqrt(2 pi) / a * [Phi((r - R + a/2) / s) - Phi((r - R - a/2) / s)]

which is P exp(-(r - R)^2 / 2 s^2) for a -> 0 and keeps the echo energy for any a. The waveform of
a pulse is the sum of its sub-rays' echoes, sampled on an absolute range grid of bin_m = c bin_ns / 2,
plus receiver noise n_k ~ N(0, noise^2) per bin.

Only the support of each pulse's echoes is sampled: its sub-rays, sorted by the start of their
support (the box widened by pad = 4 s_r; 6 s_r for the leading edge), are split into segments wherever the next support starts
after every earlier one ended; a segment whose summed sub-ray peaks stay below `threshold -
DROP_NOISE_SIGMAS noise` cannot give a detection and is not sampled (nor given noise).

Detection: a bin is an echo if W exceeds the threshold and is the maximum within +-FWHM/2 (non-
maximum suppression) with a prominence >= max(3 noise, 10 % of its height); its amplitude A by the
three-point Gaussian (log-parabola) interpolation.
Timing (cfg.timing, docs/lidar.md "Echo timing"): peak = the log-parabola vertex; cfd = the rising
edge's crossing r_c of f A, range r_c + s_r sqrt(-2 ln f); leading_edge = the crossing r_c of the
threshold T, range r_c + s_r sqrt(2 ln(A / T)) (walk corrected). Each is exact for an isolated
Gaussian echo (the crossing from the log-parabola through the three bins around it).
The receiver (config.ReceiverConfig, with noise) adds its amplitude walk (walk_bias_m: the leading
edge calibrated at one amplitude instead of per echo, the cfd / peak comparator's ~ 1/sqrt(A) delay)
and the range counter's least count (quantise_range, applied by lidarsim.scan).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hdtsim.lidarsim._tables import BeamParams, DetectionParams, WaveformParams
from hdtsim.lidarsim.config import RadiometryConfig, ReceiverConfig, WaveformConfig

if TYPE_CHECKING:
    from hdtsim.lidarsim.beam import BeamLayout

C_M_S = 299_792_458.0
PROMINENCE_FRACTION = 0.1
BOX_AS_GAUSSIAN = 0.5  # box widths below this many pulse sigmas are sampled as a wider Gaussian
PAD_SIGMAS = 4.0  # each echo is sampled out to this many pulse sigmas beyond its box
# leading_edge: a fixed threshold T crosses an echo of peak A at s sqrt(2 ln(A / T)) before its peak, 4 s
# beyond A = 3000 T (within 35 m in hdt1b): its echoes are sampled out to 6 s (the edge lattice's reach,
# _echo.ERF_SATURATED), which times echoes up to A ~ 3e6 T (0.15 W) from their own edge
LE_PAD_SIGMAS = 6.0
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


def beam_params(layout: BeamLayout, rc: RadiometryConfig, cfg: WaveformConfig) -> BeamParams:
    """The chain's sub-rays and lidar-equation constants: the layout's transverse offsets, weights and
    cell widths, k_pow = P_t A_r eta / pi, the two-way extinction, the power gate max_range_m + pad."""
    k_pow = rc.peak_power_w * (np.pi * rc.receiver_aperture_diameter_m ** 2 / 4) * rc.system_efficiency / np.pi
    atm_k = 2.0 * rc.atmosphere_extinction_per_km * 1e-3
    r_gate = cfg.max_range_m + PAD_SIGMAS * range_sigma_m(cfg)
    return BeamParams(offsets=np.ascontiguousarray(layout.transverse_offsets()),
                      weight=np.ascontiguousarray(layout.weight),
                      cell_width=np.ascontiguousarray(layout.cell_width_rad), k_pow=float(k_pow), atm_k=float(atm_k),
                      r_gate=float(r_gate), max_extent=float(MAX_EXTENT_M))


def waveform_params(cfg: WaveformConfig, noise: bool, noise_key: np.uint64 | int = 0) -> WaveformParams:
    """The chain's waveform grid, echo model and receiver noise (noise_power_w per bin if `noise`,
    else none; counter-based under noise_key)."""
    from hdtsim.lidarsim._echo import edge_lattice
    sig, bm = range_sigma_m(cfg), bin_m(cfg)
    floor_w, drop_w = sampling_floors_w(cfg)
    T, D, zmin = edge_lattice(bm / sig)
    pad = (LE_PAD_SIGMAS if cfg.timing == "leading_edge" else PAD_SIGMAS) * sig
    return WaveformParams(sigma=float(sig), pad=float(pad), bin_m=float(bm), floor_w=float(floor_w),
                          drop_w=float(drop_w), box_as_gauss=float(BOX_AS_GAUSSIAN), lattice_phi=T, lattice_pdf=D,
                          lattice_zmin=float(zmin), noise_w=float(cfg.noise_power_w) if noise else 0.0,
                          noise_key=np.uint64(noise_key))


def detection_params(cfg: WaveformConfig, receiver: ReceiverConfig | None = None) -> DetectionParams:
    """The chain's detection and timing constants; `receiver` (None: the ideal receiver) adds its
    amplitude walk (walk_bias_m)."""
    half, wlen_half = peak_windows_bins(cfg)
    walk = receiver is not None and receiver.walk
    a_ref = float(receiver.walk_reference_w) if receiver is not None else float(cfg.threshold_w)
    le_off = range_sigma_m(cfg) * float(np.sqrt(2.0 * np.log(max(a_ref / cfg.threshold_w, 1.0))))
    return DetectionParams(threshold_w=float(cfg.threshold_w), half=int(half), wlen_half=int(wlen_half),
                           prominence_noise_w=float(cfg.noise_power_w), prominence_fraction=float(PROMINENCE_FRACTION),
                           timing=int(TIMING_CODE[cfg.timing]), cfd_fraction=float(cfg.cfd_fraction),
                           le_walk=int(walk), le_offset_m=float(le_off),
                           comparator_walk_m=float(receiver.comparator_walk_m) if walk else 0.0,
                           walk_reference_w=a_ref)


def walk_bias_m(amplitude_w: np.ndarray, cfg: WaveformConfig, receiver: ReceiverConfig) -> np.ndarray:
    """The closed-form range bias (measured minus true, m) of an isolated Gaussian echo of peak
    amplitude A (>= the threshold T) from the receiver's amplitude walk, calibrated at A_ref
    (docs/lidar.md "Receiver errors"): leading_edge s (sqrt(2 ln(A_ref/T)) - sqrt(2 ln(A/T))) (a fixed
    threshold crosses a stronger echo earlier); cfd and peak w (sqrt(T/A) - sqrt(T/A_ref)) (the
    comparator's delay ~ 1/sqrt(slope)); zero without walk."""
    A = np.asarray(amplitude_w, float)
    T = cfg.threshold_w
    if not receiver.walk:
        return np.zeros_like(A)
    if cfg.timing == "leading_edge":
        s = range_sigma_m(cfg)
        return s * (np.sqrt(2.0 * np.log(receiver.walk_reference_w / T)) - np.sqrt(2.0 * np.log(np.maximum(A / T, 1.0))))
    return receiver.comparator_walk_m * (np.sqrt(T / A) - np.sqrt(T / receiver.walk_reference_w))


def quantise_range(range_m: np.ndarray, resolution_m: float) -> np.ndarray:
    """The recorded range on the counter's least count q: q round(r / q) (a counter that truncates
    its count, with the instrument's range offset calibrated to the bin centre); q = 0: unchanged."""
    r = np.asarray(range_m, float)
    if resolution_m <= 0:
        return r
    return resolution_m * np.round(r / resolution_m)


@dataclass(frozen=True)
class Echoes:
    row: np.ndarray  # (E,) pulse row in the batch, sorted by row then range
    range_m: np.ndarray  # (E,)
    amplitude_w: np.ndarray  # (E,) interpolated peak of the waveform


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
