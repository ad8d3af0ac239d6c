"""Shared set-up of the LIDAR tests: the `small` target built once per process, static poses."""
from __future__ import annotations

import functools
import os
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
    return types.SimpleNamespace(target=TargetConfig.model_validate(raw["target"]),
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
