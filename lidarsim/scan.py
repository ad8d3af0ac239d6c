"""The scanning LIDAR over a pose history: pattern -> per-pulse pose -> sub-rays -> one batched cast
per batch (`frames_per_batch` frames, cut to at most `max_subrays_per_batch` sub-rays) -> lidar
equation -> waveforms -> echoes -> recorded returns and truth.

No per-pulse or per-sub-ray Python loop: every step works on whole arrays of a batch; the only
loops are over batches and over the frames of a batch (for their noise streams).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from hdtsim.core.seeds import stream
from hdtsim.lidarsim._tables import ChainConstants, PulseBatch
from hdtsim.lidarsim.beam import BeamLayout, beam_layout, direction_l
from hdtsim.lidarsim.cast import SceneGeometry
from hdtsim.lidarsim.config import LidarConfig, pulses_per_batch
from hdtsim.lidarsim.pattern import PulseSchedule, ScanPulses
from hdtsim.lidarsim.waveform import Echoes, quantise_range, select_returns

if TYPE_CHECKING:  # scipy's Rotation (core.frames) and numba load with the first scan, not at import
    from hdtsim.core.frames import Pose

PoseFn = Callable[[np.ndarray], "Pose"]  # t (P,) -> Pose with rotation R_mrf_lidar (P) and t_mrf_lidar (P, 3)



@dataclass
class LidarRecord:
    returns: dict[str, np.ndarray]  # LIDAR_SCHEMA columns
    truth: dict[str, np.ndarray]  # LIDAR_TRUTH_SCHEMA columns
    returns_truth: dict[str, np.ndarray]
    parts_truth: dict[str, np.ndarray]
    layout: BeamLayout
    stats: dict = field(default_factory=dict)


def _waveforms(res, batch, consts, cap_e: int, cap_wf: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The batch's recorded waveforms as (offsets (P + 1), bins, power_w): the first pass's samples, and
    for pulses with more than cap_wf samples a second pass with room for all of them."""
    from hdtsim.lidarsim._fused import pulse_chain

    n_wf, wf, wf_bin = res.n_wf, res.wf, res.wf_bin
    over = np.flatnonzero(n_wf > cap_wf)
    if len(over):
        cap2 = int(n_wf[over].max())
        res2 = pulse_chain(over.astype(np.int64), batch, consts.scene, consts.beam, consts.wave, consts.det, cap_e, cap2)
        wf2 = np.zeros((len(n_wf), cap2))
        bin2 = np.zeros((len(n_wf), cap2), np.int64)
        wf2[:, :cap_wf], bin2[:, :cap_wf] = wf, wf_bin
        wf2[over], bin2[over] = res2.wf, res2.wf_bin
        wf, wf_bin = wf2, bin2
    keep = np.arange(wf.shape[1])[None, :] < n_wf[:, None]
    offsets = np.concatenate([[0], np.cumsum(n_wf)]).astype(np.int64)
    return offsets, wf_bin[keep], wf[keep]


def _cat(chunks: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    if not chunks:
        return {}
    return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}


class _FrameStreams:
    """The per-frame noise streams of a scan ("lidarsim.<name>.<frame>"), each kept open from the
    frame's first batch to its last: a frame split across batches continues its stream where the
    previous batch stopped, so every draw is the one drawing the whole frame at once would give
    (numpy's Generator fills normal draws one after the other: n1 then n2 draws == n1 + n2 draws)."""

    def __init__(self, seed: int, name: str):
        self.seed, self.name = seed, name
        self._open: dict[int, np.random.Generator] = {}

    def normal(self, frame: int, sigma: float, size) -> np.ndarray:
        g = self._open.get(frame)
        if g is None:
            g = self._open[frame] = stream(self.seed, f"lidarsim.{self.name}.{frame}")
        return g.normal(0.0, sigma, size)

    def close_before(self, frame: int) -> None:
        """Forget the streams of frames before `frame` (frames ascend: they are done)."""
        for f in [f for f in self._open if f < frame]:
            del self._open[f]


def _angle_noise(cfg: LidarConfig, pulses: ScanPulses, mirror: _FrameStreams, encoder: _FrameStreams):
    """Mirror jitter and encoder noise per pulse, drawn per frame from named streams (so the draws of
    a frame do not depend on the batching, nor on a frame being split across batches)."""
    P = len(pulses)
    jit = np.zeros((P, 2))
    enc = np.zeros((P, 2))
    if not cfg.noise:
        return jit, enc
    frames, starts = np.unique(pulses.frame, return_index=True)
    bounds = np.append(starts, P)
    sj, se = cfg.scan.mirror_jitter_urad * 1e-6, cfg.scan.encoder_noise_urad * 1e-6
    for f, lo, hi in zip(frames, bounds[:-1], bounds[1:]):
        n = hi - lo
        jit[lo:hi] = mirror.normal(int(f), 1.0, (n, 2)) * sj
        enc[lo:hi] = encoder.normal(int(f), 1.0, (n, 2)) * se
    return jit, enc


def _range_noise(cfg: LidarConfig, frame_of_return: np.ndarray, frames: np.ndarray, streams: _FrameStreams) -> np.ndarray:
    """Timing jitter of each recorded return, drawn per frame from its own stream in the order of the
    frame's returns (a frame split across batches continues its stream, so the draws do not depend on
    the batching)."""
    out = np.zeros(len(frame_of_return))
    if not cfg.noise or cfg.waveform.range_noise_m <= 0 or len(out) == 0:
        return out
    bounds = np.searchsorted(frame_of_return, np.append(frames, frames[-1] + 1))
    for f, lo, hi in zip(frames, bounds[:-1], bounds[1:]):
        if hi > lo:
            out[lo:hi] = streams.normal(int(f), cfg.waveform.range_noise_m, hi - lo)
    return out


def batch_bounds(frame_first: np.ndarray, n_pulses: int, frames_per_batch: int,
                 max_pulses: int) -> list[tuple[int, int, int]]:
    """The batches of a scan as (lo, hi, frames_done) pulse-index ranges [lo, hi): groups of
    `frames_per_batch` whole frames (frame k's pulses are [frame_first[k], frame_first[k + 1]), the
    last ends at n_pulses), each group cut into consecutive pieces of at most `max_pulses` pulses (a
    frame larger than that is split across batches); frames_done = the frames complete once the
    batch is done (the progress count)."""
    starts = np.asarray(frame_first, np.int64)
    ends = np.append(starts[1:], n_pulses)
    out = []
    for b0 in range(0, len(starts), frames_per_batch):
        lo, hi = int(starts[b0]), int(ends[min(b0 + frames_per_batch, len(starts)) - 1])
        for c0 in range(lo, hi, max_pulses):
            c1 = min(c0 + max_pulses, hi)
            out.append((c0, c1, int(np.searchsorted(ends, c1, side="right"))))
    return out


def chain_constants(cfg: LidarConfig, geometry: SceneGeometry, layout: BeamLayout,
                    noise_key: np.uint64) -> ChainConstants:
    """The batch-independent inputs of lidarsim._fused.pulse_chain: the scene's tables, the beam and
    lidar equation, the waveform (receiver noise under noise_key when cfg.noise) and detection (the
    receiver's amplitude walk when cfg.noise: noise false is the exact instrument)."""
    from hdtsim.lidarsim.waveform import beam_params, detection_params, waveform_params

    return ChainConstants(scene=geometry.tables(), beam=beam_params(layout, cfg.radiometry, cfg.waveform),
                          wave=waveform_params(cfg.waveform, cfg.noise, noise_key),
                          det=detection_params(cfg.waveform, cfg.receiver if cfg.noise else None))


Sink = Callable[[dict, dict, dict, dict], None]  # (returns, truth, returns_truth, parts_truth) of one batch


# waveform samples kept per pulse in the first pass of a batch with cfg.write_waveforms (pulses with
# more are run again with room for all of theirs)
WAVEFORM_CAP = 256


def simulate_scan(cfg: LidarConfig, geometry: SceneGeometry, pulses: ScanPulses | PulseSchedule,
                  pose_fn: PoseFn, seed: int, sink: Sink | None = None,
                  ticks: Callable[[int, int], None] | None = None, waveform_sink=None) -> LidarRecord:
    """Simulate every pulse of `pulses` (sorted by time, whole frames contiguous): a ScanPulses, or a
    PulseSchedule that builds each batch's pulses when it is cast (the scan then holds no per-pulse
    array longer than a batch).

    Per batch (`frames_per_batch` frames, cut into pieces of at most `max_subrays_per_batch`
    sub-rays: `batch_bounds`; a split frame's noise draws are those of the whole frame): the pose
    of every pulse (compiled spline), its beam axes in the MRF, one Mitsuba traversal of all
    sub-rays (expanded from the per-pulse beams inside the kernel), then lidarsim._fused.pulse_chain:
    per pulse the float64 refinement, lidar equation, waveform with counter-based receiver noise,
    detection and truth; numpy only selects the returns and assembles the tables.

    With `sink`, each batch's four tables go to sink(returns, truth, returns_truth, parts_truth) as
    soon as the batch is done (lidarsim.io.LidarTableWriter writes them while the scan runs) and
    the returned record's tables stay empty: memory is bounded by the batch, not the scan.
    `ticks(frames_done, frames_total)` is called after each batch (a progress bar's hook).

    With cfg.write_waveforms and a `waveform_sink`, each batch's sampled receive waveforms (the
    samples detection saw, noise included, segment by segment with their absolute range bins) go to
    waveform_sink(pulse, t_s, offsets, bins, power_w): pulse i's samples are [offsets[i], offsets[i+1])."""
    from hdtsim.lidarsim._fused import pulse_chain
    from hdtsim.lidarsim._pose import beam_axes_mrf
    from hdtsim.lidarsim._truth import compact_parts

    layout = beam_layout(cfg.beam.divergence_mrad * 1e-3, cfg.beam.n_subrays, cfg.beam.truncation)
    N = layout.n
    wcfg = cfg.waveform
    noise_key = np.uint64(stream(seed, "lidarsim.waveform").integers(0, 2 ** 63, dtype=np.int64))
    consts = chain_constants(cfg, geometry, layout, noise_key)
    off = consts.beam.offsets
    origin = np.asarray(geometry.bundle.origin_mrf_m, float)
    cap_e = max(4, wcfg.max_returns)
    frame_ids, frame_first = pulses.frame_starts()  # ValueError unless the frames ascend
    out_r, out_t, out_rt, out_pt = [], [], [], []
    timing = {"pose_s": 0.0, "cast_s": 0.0, "trace_s": 0.0, "waveform_s": 0.0, "other_s": 0.0}
    n_sub = 0
    n_ret = 0
    batches = batch_bounds(frame_first, len(pulses), cfg.frames_per_batch, pulses_per_batch(cfg, N))
    n_frames = len(frame_ids)
    mirror, encoder, ranging = (_FrameStreams(seed, n) for n in ("mirror", "encoder", "range"))
    for lo, hi, frames_done in batches:
        sel = slice(lo, hi)
        t0 = time.perf_counter()
        pb = pulses.take(sel)
        P = hi - lo
        fb = np.unique(pb.frame)
        for st in (mirror, encoder, ranging):
            st.close_before(int(fb[0]))
        jit, enc = _angle_noise(cfg, pb, mirror, encoder)  # per frame streams: the same draws as for the whole scan
        az = pb.az_cmd_rad + jit[:, 0]
        el = pb.el_cmd_rad + jit[:, 1]
        fast_pose = getattr(pose_fn, "arrays", None)
        if fast_pose is not None:
            R, org, q = fast_pose(pb.t)
        else:
            pose = pose_fn(pb.t)
            R = pose.rotation.as_matrix().reshape(P, 3, 3)
            org = np.asarray(pose.translation_m, float).reshape(P, 3)
            q = pose.rotation.as_quat().reshape(P, 4)
        org = np.ascontiguousarray(org, dtype=float)
        B, A, E, beams32 = beam_axes_mrf(az, el, np.ascontiguousarray(R, dtype=float), org, origin)
        t1 = time.perf_counter()
        t32, shape, prim = geometry.trace_beams(beams32, off, coherent=cfg.coherent)
        t2 = time.perf_counter()
        batch = PulseBatch(origin=org, boresight=B, e_az=A, e_el=E, t32=t32, shape=shape, prim=prim,
                           pulse_id=np.ascontiguousarray(pb.pulse, dtype=np.int64))
        cap_wf = WAVEFORM_CAP if (cfg.write_waveforms and waveform_sink is not None) else 0
        res = pulse_chain(np.arange(P, dtype=np.int64), batch, consts.scene, consts.beam, consts.wave, consts.det,
                          cap_e, cap_wf)
        if cap_wf:
            waveform_sink(pb.pulse, pb.t, *_waveforms(res, batch, consts, cap_e, cap_wf))
        n_echo = res.n_echo
        echo_fields = ("echo_range", "echo_amplitude", "echo_part", "echo_fraction", "echo_true_range", "echo_xyz")
        echo = {k: getattr(res, k) for k in echo_fields}
        over = np.flatnonzero(n_echo > cap_e)
        if len(over):  # rare: more echoes than slots; those pulses again with room for all
            cap2 = int(n_echo.max())
            res2 = pulse_chain(over, batch, consts.scene, consts.beam, consts.wave, consts.det, cap2, 0)
            for k in echo_fields:
                gw = np.zeros((P, cap2) + echo[k].shape[2:], echo[k].dtype)
                gw[:, :cap_e] = echo[k]
                gw[over] = getattr(res2, k)
                echo[k] = gw
            cap_e_b = cap2
        else:
            cap_e_b = cap_e
        e_rng, e_amp, e_part, e_frac, e_tr, e_xyz = (echo[k] for k in echo_fields)
        b_hit, b_rng, b_part, b_xyz = res.bore_hit, res.bore_range, res.bore_part, res.bore_xyz
        nk, kp, kf = res.n_slots, res.slot_part, res.slot_weight
        dom_id, dom_f, sec_id, sec_f = res.dominant_id, res.dominant_fraction, res.second_id, res.second_fraction
        miss, n_parts = res.miss_fraction, res.n_parts
        t3 = time.perf_counter()

        # ---------------------------------------------------------------- echoes -> recorded returns
        valid = np.arange(cap_e_b)[None, :] < n_echo[:, None]
        ech = Echoes(row=np.nonzero(valid)[0], range_m=e_rng[valid], amplitude_w=e_amp[valid])
        ret = select_returns(ech, wcfg)
        rows = ret.row
        r_meas = ech.range_m[ret.echo] + _range_noise(cfg, pb.frame[rows], fb, ranging)
        if cfg.noise:  # the range counter's least count (after its timing jitter)
            r_meas = quantise_range(r_meas, cfg.receiver.range_resolution_m)
        az_e = az[rows] + enc[rows, 0]
        el_e = el[rows] + enc[rows, 1]
        p_l = r_meas[:, None] * direction_l(az_e, el_e)
        c_r = ({
            "pulse": pb.pulse[rows], "t_s": pb.t[rows], "frame": pb.frame[rows], "line": pb.line[rows],
            "sample": pb.sample[rows], "az_cmd_rad": pb.az_cmd_rad[rows], "el_cmd_rad": pb.el_cmd_rad[rows],
            "az_enc_rad": az_e, "el_enc_rad": el_e, "range_m": r_meas, "intensity_w": ech.amplitude_w[ret.echo],
            "return_number": ret.return_number.astype(np.int32),
            "number_of_returns": ret.number_of_returns.astype(np.int32),
            "x_l_m": p_l[:, 0], "y_l_m": p_l[:, 1], "z_l_m": p_l[:, 2],
        })

        # ---------------------------------------------------------------- truth of each return
        re = ret.echo
        xyz = e_xyz[valid][re]
        c_rt = ({"pulse": pb.pulse[rows], "return_number": ret.return_number.astype(np.int32),
                       "part_id": e_part[valid][re], "part_fraction": e_frac[valid][re],
                       "true_range_m": e_tr[valid][re],
                       "x_mrf_m": xyz[:, 0], "y_mrf_m": xyz[:, 1], "z_mrf_m": xyz[:, 2]})

        # ---------------------------------------------------------------- truth of each pulse
        krow, kpart, frac = compact_parts(kp, kf, nk)
        c_pt = {"pulse": pb.pulse[krow], "part_id": kpart, "energy_fraction": frac}
        c_t = ({
            "pulse": pb.pulse, "t_s": pb.t, "frame": pb.frame, "line": pb.line, "sample": pb.sample,
            "az_rad": az, "el_rad": el, "x_mrf_m": org[:, 0], "y_mrf_m": org[:, 1], "z_mrf_m": org[:, 2],
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
            "hit": b_hit, "hit_x_mrf_m": b_xyz[:, 0], "hit_y_mrf_m": b_xyz[:, 1], "hit_z_mrf_m": b_xyz[:, 2],
            "hit_part_id": b_part, "hit_range_m": b_rng,
            "dominant_part_id": dom_id, "dominant_fraction": dom_f, "second_part_id": sec_id,
            "second_fraction": sec_f, "miss_fraction": miss, "n_parts": n_parts, "mixedness": 1.0 - dom_f,
            "n_returns": np.bincount(rows, minlength=P).astype(np.int32),
        })
        n_ret += len(rows)
        if sink is not None:
            sink(c_r, c_t, c_rt, c_pt)
        else:
            out_r.append(c_r)
            out_t.append(c_t)
            out_rt.append(c_rt)
            out_pt.append(c_pt)
        del c_r, c_t, c_rt, c_pt, res, batch, echo
        t4 = time.perf_counter()
        timing["pose_s"] += t1 - t0
        timing["cast_s"] += t2 - t1
        timing["trace_s"] += t2 - t1
        timing["waveform_s"] += t3 - t2
        timing["other_s"] += t4 - t3
        n_sub += P * N
        if ticks is not None:
            ticks(frames_done, n_frames)
    stats = {"n_pulses": int(len(pulses)), "n_subrays": int(n_sub), "n_subrays_per_pulse": N, **timing}
    rec = LidarRecord(returns=_cat(out_r), truth=_cat(out_t), returns_truth=_cat(out_rt), parts_truth=_cat(out_pt),
                      layout=layout, stats=stats)
    rec.stats["n_returns"] = int(n_ret)
    return rec


def scans_of_target(rec: LidarRecord, part_kind: dict[int, str], min_returns: int) -> tuple[int, dict[int, int]]:
    """Frames with at least `min_returns` returns from the target (any part but the ground)."""
    if not rec.returns:
        return 0, {}
    frame = rec.returns["frame"]
    pid = rec.returns_truth["part_id"]
    kinds = np.array([part_kind.get(int(p), "none") for p in range(int(pid.max(initial=0)) + 1)], dtype=object)
    on_target = (pid > 0) & (kinds[pid] != "ground")
    per_frame = {int(f): int(n) for f, n in zip(*np.unique(frame[on_target], return_counts=True))}
    return sum(1 for n in per_frame.values() if n >= min_returns), per_frame
