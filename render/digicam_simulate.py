"""The digicam run: frame times from the LED activation, camera poses from the sled, rendering,
exposure and noise, files (sensors/digicam/, truth/digicam_truth.parquet)."""
from __future__ import annotations

import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.rundir import RunDir
from hdtsim.core.scene_model import SceneModel
from hdtsim.core.seeds import seed_sequence, stream
from hdtsim.render import digicam_io as dio
from hdtsim.render import exposure as ex
from hdtsim.render.calibration import board_geometry, render_calibration_images, survey_board_poses, views_document
from hdtsim.core.cpus import cpu_share
from hdtsim.render.camera_model import CameraModel
from hdtsim.render.digicam import DigicamRenderer, LightTable, light_table
from hdtsim.render.scene import build_scene

# threads that finish frames (exposure, noise, PNG) while the main thread plans and casts: the finishing
# (~7.5 ms of CPU a frame) was the stage's critical path with one (hdt1b at load ~3: 4.4 -> 3.9 s wall
# with two, docs/digicam.md); each frame has its own noise stream and file, so the bytes do not depend
# on which thread finishes which frame
FINISH_THREADS = 2
PoseFn = Callable[[np.ndarray], tuple[Rotation, np.ndarray]]  # t (N,) -> R_mrf_cam[N], t_mrf_cam (N, 3)


@dataclass(frozen=True)
class FrameTimes:
    t_exposure_start_s: np.ndarray  # (F,)
    exposure_s: float
    led_t_s: float

    @property
    def t_mid_s(self) -> np.ndarray:
        return self.t_exposure_start_s + 0.5 * self.exposure_s


def frame_times(dcfg, led_t_s: float, t_range_s: tuple[float, float], stop_fn: Callable[[np.ndarray], np.ndarray],
                rng: np.random.Generator) -> FrameTimes:
    """A free-running camera: exposures start every 1/fps with a random phase to the LED; the record
    starts `frames_before_led` frames before the LED and stops once stop_fn(t_mid) is true."""
    seq, exp_s = dcfg.sequence, dcfg.exposure.exposure_s
    period = 1.0 / seq.fps_hz
    phase = rng.uniform(0.0, 1.0)
    first = led_t_s - (seq.frames_before_led + phase) * period
    k = np.arange(seq.max_frames)
    starts = first + k * period
    ok = (starts >= t_range_s[0]) & (starts + exp_s <= t_range_s[1])
    starts = starts[ok]
    stop = stop_fn(starts + 0.5 * exp_s)
    if stop.any():
        starts = starts[: int(np.argmax(stop))]
    return FrameTimes(starts, exp_s, led_t_s)


@dataclass
class DigicamResult:
    n_frames: int
    led_frame: int | None
    truth: dict[str, np.ndarray]
    seconds: dict[str, float] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)


def frame_rng(seed: int, k: int, name: str = "digicam.noise") -> np.random.Generator:
    """The noise generator of frame k: child k of the stream `name` (independent of other frames)."""
    ss = seed_sequence(seed, name)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(ss.entropy, spawn_key=(k,))))


def finish_frame(renderer: DigicamRenderer, dcfg, rad, t_start: float, led_t_s: float | None,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """Radiance to the recorded frame: LED, camera equation, PSF, noise. (8-bit image, electrons, LED lit fraction)."""
    cam = renderer.cam
    lit = ex.lit_fraction(t_start, dcfg.exposure.exposure_s, led_t_s, dcfg.led.duration_s)
    led_e = ex.led_electrons(cam, dcfg.exposure, dcfg.led, lit)
    e = ex.expected_electrons(rad, cam, dcfg.exposure, dcfg.psf, led_e)
    return ex.digitize(e, dcfg.exposure, rng), e, lit


def _finish_and_write(renderer: DigicamRenderer, dcfg, run: RunDir, rad, t_start: float, led_t_s: float | None,
                      seed: int, k: int, exr_dir) -> float:
    """Frame k from its radiance to its files (PNG, optional EXR); returns the LED lit fraction."""
    img, e, lit = finish_frame(renderer, dcfg, rad, t_start, led_t_s, frame_rng(seed, k))
    dio.write_png(dio.frame_path(run, k), img)
    if dcfg.write_exr:
        dio.write_exr(exr_dir / f"{k:06d}.exr", e)
    return lit


def render_frame(renderer: DigicamRenderer, dcfg, poses: PoseFn, t_start: float, led_t_s: float | None,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, int, float]:
    """One recorded frame: (8-bit image, expected electrons, most sub-frames of any light, LED lit fraction)."""
    rad, n_sub, _ = renderer.exposure_radiance(poses, t_start, dcfg.exposure.exposure_s)
    img, e, lit = finish_frame(renderer, dcfg, rad, t_start, led_t_s, rng)
    return img, e, n_sub, lit


def simulate_digicam(run: RunDir, dcfg, target_truth, model: SceneModel, poses: PoseFn,
                     t_range_s: tuple[float, float], led_t_s: float, seed: int,
                     lights: LightTable | None = None, wall_z_m: float | None = None,
                     camera: CameraModel | None = None, T_bench_cam=None,
                     ticks: Callable[[int, int], None] | None = None) -> DigicamResult:
    """Render the whole sequence and the calibration views into the run directory. With the camera's
    exact bench mounting `T_bench_cam` (a core.frames.Pose) the calibration views' surveyed board
    poses in the bench frame are written too (calibration/views.json). `ticks(frames_done, frames_total)`
    is called after each batch of frames (a progress bar's hook)."""
    secs: dict[str, float] = {}
    t0 = time.perf_counter()
    cam = camera or CameraModel.from_config(dcfg.camera)
    lights = lights or light_table(target_truth)
    # the digicam casts preliminary intersections only (the first shape a ray meets): the surfaces'
    # BSDFs play no part, so it shares the LIDAR's scene (render.scene caches it per process)
    bundle = build_scene(model, hemisphere_mode="analytic")
    renderer = DigicamRenderer(bundle, cam, lights, dcfg.sampling, dcfg.psf)
    secs["setup"] = time.perf_counter() - t0

    wz = float(target_truth.t_mrf_wall_m[2]) if wall_z_m is None else wall_z_m

    def stop_fn(t):
        return poses(t)[1][:, 2] > wz + dcfg.sequence.stop_after_wall_m

    ft = frame_times(dcfg, led_t_s, t_range_s, stop_fn, stream(seed, "digicam.timing"))
    F, L = len(ft.t_exposure_start_s), len(lights.ids)
    t1 = time.perf_counter()
    led_frame, n_sub_all, exr_dir = None, [], dio.digicam_dir(run) / "exr"
    R_mid, t_mid = poses(ft.t_mid_s) if F else (None, np.zeros((0, 3)))
    truth_rows = []
    nb = dcfg.sampling.batch_frames
    pending: deque = deque()  # (k, n_sub, light truth, future lit fraction), in frame order

    def collect():
        nonlocal led_frame
        k, n_sub, lt, fut = pending.popleft()
        lit = fut.result()
        if lit > 0 and led_frame is None:
            led_frame = k
        n_sub_all.append(n_sub)
        truth_rows.append((k, n_sub, lit, lt))

    def calibration() -> None:
        if dcfg.calibration.n_views > 0:
            images, views = render_calibration_images(cam, dcfg, stream(seed, "digicam.calibration"),
                                                      stream(seed, "digicam.calibration.noise"), grid=renderer.rays)
            board = board_geometry(dcfg.calibration)
            dio.write_calibration(run, images, board)
            _write_calibration_truth(run, views, T_bench_cam)
            if T_bench_cam is not None:
                from hdtsim.core.digicam_schema import CALIBRATION_DIR, VIEWS_JSON
                from hdtsim.core.rundir import write_json_atomic

                measured = survey_board_poses(views, T_bench_cam, dcfg.calibration,
                                              stream(seed, "digicam.calibration_survey"))
                write_json_atomic(dio.digicam_dir(run) / CALIBRATION_DIR / VIEWS_JSON,
                                  views_document(measured, dcfg.calibration))

    # a frame's exposure, noise and files (numpy, RNG fills and PNG coding release the GIL) run on
    # FINISH_THREADS threads while the next batch is planned and cast; each frame has its own noise stream
    # (one in a campaign worker whose share of the cores is one: core.cpus.cpu_share)
    finish_threads = max(1, min(FINISH_THREADS, cpu_share()[1]))
    with ThreadPoolExecutor(max_workers=finish_threads, thread_name_prefix="digicam-finish") as finisher:
        for k0 in range(0, F, nb):
            ks = np.arange(k0, min(F, k0 + nb))
            rendered = renderer.render_exposures(poses, ft.t_exposure_start_s[ks], ft.exposure_s)
            lts = renderer.light_truths(R_mid[ks], t_mid[ks])
            for k, (rad, n_sub, _), lt in zip(ks, rendered, lts):
                fut = finisher.submit(_finish_and_write, renderer, dcfg, run, rad, float(ft.t_exposure_start_s[k]),
                                      led_t_s, seed, int(k), exr_dir)
                pending.append((int(k), n_sub, lt, fut))
            while len(pending) > 2 * nb:  # at most two batches of radiance images held
                collect()
            if ticks is not None:
                ticks(int(ks[-1]) + 1, F)
        # the calibration views (their own streams and files) while the finishing threads finish the
        # last frames
        t3 = time.perf_counter()
        calibration()
        secs["calibration"] = time.perf_counter() - t3
        while pending:
            collect()
    secs["frames"] = time.perf_counter() - t1 - secs["calibration"]

    q = R_mid.as_quat() if F else np.zeros((0, 4))
    rep = lambda a: np.repeat(np.asarray(a), L)  # noqa: E731
    truth = {
        "frame_index": rep(np.arange(F)), "t_s": rep(ft.t_mid_s), "t_exposure_start_s": rep(ft.t_exposure_start_s),
        "exposure_s": np.full(F * L, ft.exposure_s),
        "n_subframes": np.concatenate(n_sub_all).astype(np.int32) if F else np.zeros(0, np.int32),
        "led_lit_fraction": rep([r[2] for r in truth_rows]),
        "cam_x_m": rep(t_mid[:, 0]), "cam_y_m": rep(t_mid[:, 1]), "cam_z_m": rep(t_mid[:, 2]),
        "qx": rep(q[:, 0]), "qy": rep(q[:, 1]), "qz": rep(q[:, 2]), "qw": rep(q[:, 3]),
        "light_index": np.tile(np.arange(L), F), "light_id": list(lights.ids) * F,
    }
    def stack(attr):
        return np.concatenate([getattr(r[3], attr) for r in truth_rows]) if F else np.zeros(0)
    uv = np.concatenate([r[3].uv_px for r in truth_rows]) if F else np.zeros((0, 2))
    truth.update({"u_px": uv[:, 0], "v_px": uv[:, 1], "range_m": stack("range_m"), "radius_px": stack("radius_px"),
                  "in_front": stack("in_front").astype(bool), "in_image": stack("in_image").astype(bool),
                  "occluded": stack("occluded").astype(bool)})
    truth["visible"] = truth["in_front"] & truth["in_image"] & ~truth["occluded"]

    t2 = time.perf_counter()
    meta = {"nominal_fps_hz": dcfg.sequence.fps_hz, "width_px": cam.width_px, "height_px": cam.height_px,
            "exposure_s": ft.exposure_s}
    dio.write_frames_table(run, F, meta)
    dio.write_truth_table(run, truth, {"led_frame": led_frame, "led_t_s": led_t_s, "fx_px": cam.fx, "fy_px": cam.fy,
                                       "cx_px": cam.cx, "cy_px": cam.cy, "skew": cam.skew,
                                       "dist_k1_k2_p1_p2_k3": list(cam.dist)})
    secs["tables"] = time.perf_counter() - t2
    nsub = np.array(n_sub_all).reshape(F, L) if F else np.zeros((0, L), int)
    vis = truth["visible"].reshape(F, L)
    return DigicamResult(F, led_frame, truth, secs, {
        "subframes_max": int(nsub.max(initial=0)),
        "subframes_mean_visible_light": float(nsub[vis].mean()) if vis.any() else 0.0,
        "subframes_frames_max_mean": float(nsub.max(axis=1, initial=0).mean()) if F else 0.0})


def _write_calibration_truth(run: RunDir, views, T_bench_cam=None) -> None:
    from hdtsim.core.rundir import write_json_atomic
    from hdtsim.render.calibration import exact_board_poses

    doc = {"frame": "R_cam_board, t_cam_board_m: p_cam = R p_board + t (quaternion qx qy qz qw); "
                    "q_bench_board, t_bench_board_m: the exact board pose in the bench frame",
           "views": [{"file": f"{i:02d}.png", "q_cam_board": v.R_cam_board.as_quat(), "t_cam_board_m": v.t_cam_board_m}
                     for i, v in enumerate(views)]}
    if T_bench_cam is not None:
        doc["q_bench_cam"] = T_bench_cam.rotation.as_quat()
        doc["t_bench_cam_m"] = np.asarray(T_bench_cam.translation_m, float)
        for d, T in zip(doc["views"], exact_board_poses(views, T_bench_cam)):
            d["q_bench_board"], d["t_bench_board_m"] = T.rotation.as_quat(), np.asarray(T.translation_m, float)
    write_json_atomic(run.truth / "digicam_calibration_truth.json", doc)


def sled_pose_fn(traj, alignment) -> PoseFn:
    """Camera poses from the sled: R_mrf_cam = R_mrf_bench R_bench_cam (sled.alignment.sensor_pose)."""
    from hdtsim.sled.alignment import sensor_pose

    def poses(t):
        p = sensor_pose(traj, alignment, "digicam", np.atleast_1d(np.asarray(t, float)))
        return p.rotation, np.asarray(p.translation_m, float).reshape(-1, 3)

    return poses


def run_digicam(dcfg, run: RunDir, model: SceneModel, target_truth, lights: LightTable, traj, alignment,
                led_t_s: float, seed: int, ticks: Callable[[int, int], None] | None = None) -> DigicamResult:
    """The digicam stage over what the runner holds for the run: the scene model, the target's
    analytic truth and lights, the sled's exact trajectory and bench alignment, and the LED
    activation time (sensors/timing.json's). The manifest is the caller's."""
    res = simulate_digicam(run, dcfg, target_truth, model, sled_pose_fn(traj, alignment),
                           (traj.t_start_s, traj.t_end_s), led_t_s, seed, lights=lights,
                           T_bench_cam=alignment.T_bench_digicam, ticks=ticks)
    res.seconds = {f"digicam.{k}": v for k, v in res.seconds.items()}
    return res
