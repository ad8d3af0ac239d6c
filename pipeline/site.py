"""Safe-site selection: among the safe bins reachable from the aim point (within the divert
range), the lowest-cost one; costs within `cost_tie` of the lowest are ties, broken by the
clearance (distance to the nearest unsafe or unknown bin or the map's edge), the farthest wins.
A site's clearance must be at least the lander's radius, so its whole footprint is known and safe.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage

from hdtsim.pipeline.config import SiteConfig
from hdtsim.pipeline.hazards import SAFE, HazardMaps


@dataclass(frozen=True)
class SiteResult:
    found: bool
    u_m: float = float("nan")
    v_m: float = float("nan")
    row: int = -1
    col: int = -1
    position_mrf_m: tuple[float, float, float] = (float("nan"),) * 3
    cost: float = float("nan")
    clearance_m: float = float("nan")
    n_candidates: int = 0
    reason: str = ""

    def to_json(self) -> dict:
        return asdict(self)


def clearance_map(safety: np.ndarray, bin_m: float) -> np.ndarray:
    """Distance (m) from each bin centre to the nearest non-safe bin centre (outside the map counts)."""
    safe = np.pad(safety == SAFE, 1, constant_values=False)
    return ndimage.distance_transform_edt(safe)[1:-1, 1:-1] * bin_m


def select_site(maps: HazardMaps, cfg: SiteConfig = SiteConfig()) -> SiteResult:
    e = maps.elevation
    U, V = np.meshgrid(e.u_centres, e.v_centres)
    aim = cfg.aim_point_m if cfg.aim_point_m is not None else (float(U.mean()), float(V.mean()))
    reach = np.hypot(U - aim[0], V - aim[1]) <= cfg.divert_range_m
    clear = clearance_map(maps.safety, e.bin_m)
    cand = (maps.safety == SAFE) & reach & (clear >= maps.lander_diameter_m / 2.0) & np.isfinite(maps.cost)
    n = int(cand.sum())
    if n == 0:
        return SiteResult(False, n_candidates=0, reason="no safe bin with a clear lander footprint within the divert range")
    cost = np.where(cand, maps.cost, np.inf)
    best = cost.min()
    ties = cand & (cost <= best + cfg.cost_tie)
    score = np.where(ties, clear, -np.inf)
    # farthest from hazards among ties; then lowest cost; then the first in raster order
    order = np.lexsort((np.arange(score.size), cost.ravel(), -score.ravel()))
    k = int(order[0])
    r, c = divmod(k, score.shape[1])
    p = maps.frame.to_mrf(U[r, c], V[r, c], 0.0 if not np.isfinite(e.height_m[r, c]) else e.height_m[r, c])
    return SiteResult(True, float(U[r, c]), float(V[r, c]), r, c, tuple(float(x) for x in p),
                      float(maps.cost[r, c]), float(clear[r, c]), n)
