"""The triangle mesh of the target as plain arrays (no CAD kernel needed to use it)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TriMesh:
    vertices_m: np.ndarray  # (V, 3) float64, MRF
    faces: np.ndarray  # (F, 3) int64, counter-clockwise seen from outside
    part_id: np.ndarray  # (F,) int32, indexes the parts table of target.json (0 = nothing)

    @property
    def n_triangles(self) -> int:
        return int(len(self.faces))
