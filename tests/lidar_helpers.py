"""Shared set-up of the LIDAR tests: the `small` target built once per process, static poses."""
from __future__ import annotations

import functools
import tempfile
import types
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose

ROOT = Path(__file__).resolve().parents[1]


def raw_scenario(name: str) -> dict:
    return yaml.safe_load((ROOT / "campaign" / "scenarios" / f"{name}.yaml").read_text())


def small_sections(lidar: dict | None = None, sled: dict | None = None, seed: int = 1):
    """Scenario-like namespace (target, sled, lidar, seed) for the small target, without loading the
    whole Scenario (the tests of lidarsim do not depend on the other sections)."""
    from hdtsim.lidarsim.config import LidarConfig
    from hdtsim.sled.config import SledConfig
    from hdtsim.targets.config import TargetConfig

    raw = raw_scenario("small")
    sled_raw = raw.get("sled") or {"profile": {"window_before_target_m": 250.0, "brake_start_after_target_m": 30.0,
                                                "peak_speed_m_s": 40.0}}
    if sled:
        sled_raw = {**sled_raw, **sled}
    # the design built exactly (no as-built tolerances): these tests grade the sensor against the
    # analytic model, one nominal target plane included
    target = {**raw["target"], "as_built": {**(raw["target"].get("as_built") or {}), "on": False}}
    return types.SimpleNamespace(target=TargetConfig.model_validate(target),
                                 sled=SledConfig.model_validate(sled_raw),
                                 lidar=LidarConfig.model_validate(lidar or {}), seed=seed)


@functools.lru_cache(maxsize=1)
def small_run_dir() -> Path:
    from hdtsim.core.rundir import RunDir
    from hdtsim.targets.build import build_target_into_run

    root = Path(tempfile.mkdtemp(prefix="lidar_small_"))
    sc = small_sections()
    build_target_into_run(sc.target, RunDir(root), sc.seed)
    return root


@functools.lru_cache(maxsize=2)
def small_geometry(mode: str = "analytic"):
    from hdtsim.core.rundir import RunDir
    from hdtsim.lidarsim.simulate import scene_geometry
    from hdtsim.targets.build import build_target_into_run

    sc = small_sections()
    return scene_geometry(build_target_into_run(sc.target, RunDir(small_run_dir()), sc.seed).scene, mode)


@functools.lru_cache(maxsize=1)
def small_truth():
    from hdtsim.targets.io import read_target_json

    return read_target_json(small_run_dir() / "truth" / "target.json")


def static_pose_fn(position_m, yaw_rad: float = 0.0, pitch_rad: float = 0.0):
    """R_mrf_lidar = yaw about +y then pitch (nose up about -x), constant."""
    R = Rotation.from_rotvec([0.0, yaw_rad, 0.0]) * Rotation.from_rotvec([-pitch_rad, 0.0, 0.0])
    p = np.asarray(position_m, float)

    def fn(t):
        n = len(np.atleast_1d(t))
        return Pose(Rotation.from_quat(np.tile(R.as_quat(), (n, 1))), np.tile(p, (n, 1)))

    return fn


def aim(origin, target) -> tuple[float, float]:
    """(yaw, pitch) that point L's +z from origin at target."""
    d = np.asarray(target, float) - np.asarray(origin, float)
    yaw = np.arctan2(d[0], d[2])
    pitch = np.arctan2(d[1], np.hypot(d[0], d[2]))
    return float(yaw), float(pitch)


def exact_cfg(**updates):
    """An exact instrument: no divergence, one sub-ray, no noise."""
    from hdtsim.lidarsim.config import LidarConfig

    base = {"noise": False, "beam": {"divergence_mrad": 0.0, "n_subrays": 1}}
    for k, v in updates.items():
        base[k] = {**base.get(k, {}), **v} if isinstance(v, dict) else v
    return LidarConfig.model_validate(base)


# ------------------------------------------------------------------------------ the chain on hand-built inputs
MISS_SHAPE = 0xFFFFFFFF  # Mitsuba's shape index of a miss (uint32, out of any scene's range)


def hand_scene(planes=(), spheres=(), reflectance=None):
    """lidarsim._tables.SceneTables of hand-built shapes: the planes (unit normal n, d: n . x + d = 0)
    as shapes 0.., then the spheres (centre, radius); shape k is part k + 1, of reflectance
    reflectance[k + 1] (default 1; part 0 = nothing)."""
    from hdtsim.lidarsim._tables import SceneTables
    from hdtsim.lidarsim.cast import KIND_PLANE, KIND_SPHERE

    S = len(planes) + len(spheres)
    kind = np.zeros(S, np.int8)
    cen, rad = np.zeros((S, 3)), np.zeros(S)
    pn, pd = np.zeros((S, 3)), np.zeros(S)
    for k, (n, d) in enumerate(planes):
        kind[k], pn[k], pd[k] = KIND_PLANE, n, d
    for k, (c, r) in enumerate(spheres, start=len(planes)):
        kind[k], cen[k], rad[k] = KIND_SPHERE, c, r
    refl = np.ones(S + 1) if reflectance is None else np.array(reflectance, dtype=float)
    refl[0] = 0.0
    return SceneTables(kind=kind, sphere_center=cen, sphere_radius=rad, plane_normal=pn, plane_d=pd,
                       face_offset=np.zeros(S, np.int64), face_v0=np.zeros((0, 3)), face_normal=np.zeros((0, 3)),
                       shape_part=np.arange(1, S + 1, dtype=np.int32), reflectance=refl)


def run_chain(scene, t, shape, beam, wcfg, noise: bool = False, cap_e: int = 8, cap_wf: int = 0, receiver=None):
    """lidarsim._fused.pulse_chain on hand-built hits: P pulses of N sub-rays (beam: BeamParams), all
    from the MRF origin with boresight +z, e_az = +x, e_el = +y (L at the origin, az = el = 0); sub-ray
    j of pulse p hit shape[p, j] of `scene` at distance t[p, j] (what Mitsuba would report, passed as
    float32; inf: a miss). The waveform and detection constants are the production ones of wcfg
    (waveform.waveform_params, detection_params); receiver noise only with `noise`; `receiver` (a
    config.ReceiverConfig; None: the ideal receiver) gives the discriminator's amplitude walk. Returns
    (ChainResult, Echoes, Returns) as lidarsim.scan assembles them (select_returns)."""
    from hdtsim.lidarsim._fused import pulse_chain
    from hdtsim.lidarsim._tables import PulseBatch
    from hdtsim.lidarsim.waveform import Echoes, detection_params, select_returns, waveform_params

    t = np.atleast_2d(np.asarray(t, float))
    P, N = t.shape
    assert N == len(beam.weight)
    miss = ~np.isfinite(t)
    shape = np.where(miss, MISS_SHAPE, np.broadcast_to(shape, t.shape)).astype(np.uint32)

    def axis(v):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(v, float), (P, 3)))

    batch = PulseBatch(origin=axis([0.0, 0.0, 0.0]), boresight=axis([0.0, 0.0, 1.0]), e_az=axis([1.0, 0.0, 0.0]),
                       e_el=axis([0.0, 1.0, 0.0]), t32=t.astype(np.float32).ravel(), shape=shape.ravel(),
                       prim=np.zeros(P * N, np.uint32), pulse_id=np.arange(P, dtype=np.int64))
    res = pulse_chain(np.arange(P, dtype=np.int64), batch, scene, beam, waveform_params(wcfg, noise, 7),
                      detection_params(wcfg, receiver), cap_e, cap_wf)
    assert res.n_echo.max(initial=0) <= cap_e
    valid = np.arange(cap_e)[None, :] < res.n_echo[:, None]
    ech = Echoes(row=np.nonzero(valid)[0], range_m=res.echo_range[valid], amplitude_w=res.echo_amplitude[valid])
    return res, ech, select_returns(ech, wcfg)


def chain_on_subrays(ranges, powers, wcfg, extents=None, cap_wf: int = 0, noise: bool = False, receiver=None):
    """pulse_chain on given per-sub-ray ranges, received powers and cell range extents (P, N; extents
    default 0): every sub-ray leaves the origin along the boresight and hits a plane of its own at its
    range, tilted by alpha with tan(alpha) = extent / range so that the cell extent R tan(alpha) x
    (cell width 1 rad) is the given one, its part's reflectance set so that the lidar equation (k_pow
    1, weights 1, no extinction) gives the given power. Returns run_chain's (ChainResult, Echoes,
    Returns); a sub-ray's refined range, power and extent differ from the given ones by ulps. `noise`
    and `receiver` as run_chain's (pulse p's receiver noise is that of pulse number p)."""
    from hdtsim.lidarsim.beam import beam_layout
    from hdtsim.lidarsim.config import RadiometryConfig
    from hdtsim.lidarsim.waveform import beam_params

    R = np.atleast_2d(np.asarray(ranges, float))
    pw = np.broadcast_to(np.asarray(powers, float), R.shape)
    a = np.zeros_like(R) if extents is None else np.broadcast_to(np.asarray(extents, float), R.shape)
    P, N = R.shape
    ok = np.isfinite(R)
    Rf = np.where(ok, R, 1.0)
    alpha = np.arctan2(a, Rf)
    cos_a = np.cos(alpha)
    planes = [((np.sin(al), 0.0, ca), -r * ca) for al, ca, r in zip(alpha.ravel(), cos_a.ravel(), Rf.ravel())]
    refl = np.concatenate([[0.0], (pw * Rf ** 2 / cos_a).ravel()])
    scene = hand_scene(planes=planes, reflectance=refl)
    beam = beam_params(beam_layout(0.0, 1, 1.0), RadiometryConfig(), wcfg)._replace(
        offsets=np.zeros((N, 2)), weight=np.ones(N), cell_width=np.ones(N), k_pow=1.0, atm_k=0.0)
    return run_chain(scene, np.where(ok, R, np.inf), np.arange(P * N).reshape(P, N), beam, wcfg, cap_wf=cap_wf,
                     noise=noise, receiver=receiver)
