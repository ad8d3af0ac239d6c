"""Same-shape test (paper: "Same Shape Test"): residuals of motion-corrected samples against the
analytic target r(s) = min(n.s + d, min_i(|s - c_i| - R_i)), over all samples and over those closer
to a hemisphere than to the plane."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdtsim.targets.truth import TargetTruth


@dataclass(frozen=True)
class ShapeResiduals:
    residual_m: np.ndarray  # (N,)
    nearest_hemisphere: np.ndarray  # (N,) index of the hemisphere that attains r, -1 for the plane

    @property
    def near_hazard(self) -> np.ndarray:
        return self.nearest_hemisphere >= 0

    @staticmethod
    def _stats(r: np.ndarray) -> dict[str, float]:
        if len(r) == 0:
            return {"mean_m": float("nan"), "std_m": float("nan"), "n": 0}
        return {"mean_m": float(np.mean(r)), "std_m": float(np.std(r)), "n": int(len(r))}

    def summary(self) -> dict[str, dict[str, float]]:
        return {"all": self._stats(self.residual_m), "near_hazard": self._stats(self.residual_m[self.near_hazard])}


def shape_residuals(points_mrf_m: np.ndarray, truth: TargetTruth, max_abs_m: float | None = None) -> ShapeResiduals:
    """r(s) for every point; points with |r| > max_abs_m (returns from the ground, poles, etc. far
    from the target surface) are dropped when max_abs_m is given."""
    r, which = truth.residual_and_part(np.asarray(points_mrf_m, float).reshape(-1, 3))
    if max_abs_m is not None:
        keep = np.abs(r) <= max_abs_m
        r, which = r[keep], which[keep]
    return ShapeResiduals(r, which)
