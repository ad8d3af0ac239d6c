"""Frames and rigid poses.

Convention (shared/DESIGN.md): a pose (R_a_b, t_a_b) maps a point from frame b into
frame a: p_a = R_a_b p_b + t_a_b. Rotations are scipy Rotation objects; stored
quaternions are scalar-last (qx, qy, qz, qw).

MRF: right-handed, origin at track monument M0, +z along the track in the direction of
travel, +y up, +x = y x z (to the left of the direction of travel).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

MRF_UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Pose:
    """A rigid transform p_a = R_a_b p_b + t_a_b (one pose, or a stack of N)."""

    rotation: Rotation
    translation_m: np.ndarray  # (3,) or (N, 3)

    @staticmethod
    def identity() -> "Pose":
        return Pose(Rotation.identity(), np.zeros(3))

    @staticmethod
    def from_matrix(T: np.ndarray) -> "Pose":
        T = np.asarray(T, dtype=float)
        return Pose(Rotation.from_matrix(T[..., :3, :3]), T[..., :3, 3].copy())

    def as_matrix(self) -> np.ndarray:
        R = self.rotation.as_matrix()
        t = np.asarray(self.translation_m, dtype=float)
        if R.ndim == 2:
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = t
            return T
        T = np.tile(np.eye(4), (R.shape[0], 1, 1))
        T[:, :3, :3] = R
        T[:, :3, 3] = t
        return T

    def apply(self, p_b: np.ndarray) -> np.ndarray:
        """Map points from frame b into frame a."""
        return self.rotation.apply(p_b) + self.translation_m

    def inverse(self) -> "Pose":
        R_inv = self.rotation.inv()
        return Pose(R_inv, -R_inv.apply(self.translation_m))

    def compose(self, other: "Pose") -> "Pose":
        """(a<-b) o (b<-c) = (a<-c)."""
        return Pose(self.rotation * other.rotation, self.rotation.apply(other.translation_m) + self.translation_m)

    def __matmul__(self, other: "Pose") -> "Pose":
        return self.compose(other)
