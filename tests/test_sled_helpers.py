"""Shared helpers of the sled tests: scenario sections loaded straight from the built-in YAML (so the
sled tests do not depend on the other sections' packages), and a reference strapdown integrator."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from hdtsim.core.seeds import stream
from hdtsim.sled.config import InstrumentsConfig, SledConfig
from hdtsim.targets.config import TargetConfig
from hdtsim.targets.truth import build_truth

SCENARIOS = Path(__file__).resolve().parents[1] / "campaign" / "scenarios"


def load_sections(name: str, sled_overrides: dict | None = None, instruments_overrides: dict | None = None):
    raw = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    sled_raw = dict(raw.get("sled") or {})
    sled_raw.update(sled_overrides or {})
    inst_raw = dict(raw.get("instruments") or {})
    inst_raw.update(instruments_overrides or {})
    return (TargetConfig.model_validate(raw["target"]), SledConfig.model_validate(sled_raw),
            InstrumentsConfig.model_validate(inst_raw), int(raw.get("seed", 0)))


@lru_cache(maxsize=4)
def scenario_trajectory(name: str):
    from hdtsim.sled.trajectory import build_trajectory

    tc, sc, ic, seed = load_sections(name)
    truth = build_truth(tc)
    return build_trajectory(sc, truth, stream(seed, "sled.trajectory")), truth, sc, ic, seed


def skew(v):
    z = np.zeros_like(v[..., 0])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def strapdown(dtheta, dv, h, C0: Rotation, v0, p0, omega_ie_mrf, gravity_fn):
    """A reference strapdown integration in the Earth-fixed MRF (the rotating navigation frame):
    attitude with the one-previous-sample coning correction, velocity with the rotation and sculling
    corrections and the Earth-frame rotation of the increment, gravity and Coriolis at the interval
    midpoint, trapezoidal position. Returns the attitude, velocity and position after every sample."""
    n = len(dtheta)
    C = C0
    v = np.asarray(v0, float).copy()
    p = np.asarray(p0, float).copy()
    zeta = omega_ie_mrf * h
    R_zeta = Rotation.from_rotvec(-zeta)
    Cs, vs, ps = [], np.empty((n, 3)), np.empty((n, 3))
    prev_th, prev_dv = dtheta[0], dv[0]  # first step: start-up, treat the previous sample as equal
    for k in range(n):
        th, dvk = dtheta[k], dv[k]
        phi = th + np.cross(prev_th, th) / 12.0
        dv_sf = dvk + 0.5 * np.cross(th, dvk) + (np.cross(prev_th, dvk) + np.cross(prev_dv, th)) / 12.0
        dv_n = C.apply(dv_sf)
        dv_n = dv_n - 0.5 * np.cross(zeta, dv_n)
        v_mid = v + 0.5 * dv_n
        p_mid = p + 0.5 * h * v + 0.125 * h * dv_n
        g = gravity_fn(p_mid[None, :])[0]
        v_new = v + dv_n + (g - 2.0 * np.cross(omega_ie_mrf, v_mid + 0.5 * g * h)) * h
        p = p + 0.5 * h * (v + v_new)
        v = v_new
        C = R_zeta * C * Rotation.from_rotvec(phi)
        Cs.append(C)
        vs[k], ps[k] = v, p
        prev_th, prev_dv = th, dvk
    return Rotation.concatenate(Cs), vs, ps
