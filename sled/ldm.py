"""The laser distance meter (Riegl) behind the target: range from its range centre to the sled
retro-reflector at a fixed rate, Gaussian noise, and nothing beyond its reach.

The retro-reflector faces forward (toward the LDM, which points down the track at the oncoming
sled), so a range exists only while the reflector is in front of the range centre along the
track, between `min_range_m` and `max_range_m`.
"""
from __future__ import annotations

import numpy as np

from hdtsim.sled.alignment import BenchAlignment, sensor_pose


def exact_ranges(traj, alignment: BenchAlignment, range_centre_mrf_m, t) -> tuple[np.ndarray, np.ndarray]:
    """Geometric range |p_retro(t) - c| and whether the reflector faces the LDM (ahead of it)."""
    c = np.asarray(range_centre_mrf_m, float)
    p = sensor_pose(traj, alignment, "retro", t).translation_m
    d = c - p
    forward = traj.rotation(t).apply(np.tile([0.0, 0.0, 1.0], (len(p), 1)))
    facing = np.einsum("ij,ij->i", d, forward)
    return np.linalg.norm(d, axis=1), facing > 0


def simulate_ldm(traj, alignment: BenchAlignment, range_centre_mrf_m, ldm_cfg, rng: np.random.Generator):
    """Time tags (on the rate's grid) and measured ranges inside the reach; noise from `rng`
    (the "sled.ldm" stream), drawn for every grid sample so the draws do not depend on the reach."""
    t = traj.sample_times(ldm_cfg.rate_hz)
    r, facing = exact_ranges(traj, alignment, range_centre_mrf_m, t)
    noise = rng.standard_normal(len(t)) * ldm_cfg.noise_sigma_m if ldm_cfg.noise_on else np.zeros(len(t))
    meas = r + noise
    ok = facing & (r <= ldm_cfg.max_range_m) & (r >= ldm_cfg.min_range_m) & (meas <= ldm_cfg.max_range_m)
    return {"t_s": t[ok], "range_m": meas[ok], "range_exact_m": r[ok]}
