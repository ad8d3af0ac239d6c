"""Light extraction from a digicam frame (paper: "Truth Attitude Generation").

threshold (254 dN for HDT1B) -> binary image -> connected components -> reject components whose
bounding-box width/height ratio lies outside [0.75, 1.25] (overlapping lights, stray light) ->
centroid of each remaining component, labelled in raster-scan order (the order of each
component's first pixel in a row-major scan, which is the order OpenCV's labelling assigns).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from hdtsim.pipeline.config import CentroidConfig


@dataclass(frozen=True)
class Centroids:
    xy_px: np.ndarray  # (M, 2) x (column), y (row) in OpenCV pixel coordinates (pixel centres integral)
    area_px: np.ndarray  # (M,)
    bbox: np.ndarray  # (M, 4) left, top, width, height
    n_components: int  # before the aspect-ratio test

    def __len__(self) -> int:
        return len(self.xy_px)


def extract_centroids(image: np.ndarray, cfg: CentroidConfig = CentroidConfig()) -> Centroids:
    """Centroids of the lights in one 8-bit frame (grey or colour: colour is reduced to its max channel)."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = img.max(axis=2)
    binary = (img >= cfg.threshold_dn).astype(np.uint8)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(binary, connectivity=cfg.connectivity)
    stats, cents = stats[1:], cents[1:]  # label 0 is the background
    w = stats[:, cv2.CC_STAT_WIDTH].astype(float)
    h = stats[:, cv2.CC_STAT_HEIGHT].astype(float)
    area = stats[:, cv2.CC_STAT_AREA]
    aspect = w / h
    keep = (aspect >= cfg.aspect_min) & (aspect <= cfg.aspect_max) & (area >= cfg.min_area_px)
    if cfg.max_area_px is not None:
        keep &= area <= cfg.max_area_px
    xy = cents[keep].astype(float)
    if cfg.weighting == "intensity" and keep.any():
        # intensity-weighted centroid inside each kept component (vectorised with bincount)
        lab = labels.ravel()
        wts = img.ravel().astype(float) * (lab > 0)
        rows, cols = np.indices(img.shape)
        sw = np.bincount(lab, wts, minlength=n)
        sx = np.bincount(lab, wts * cols.ravel(), minlength=n)
        sy = np.bincount(lab, wts * rows.ravel(), minlength=n)
        ids = np.nonzero(keep)[0] + 1
        xy = np.column_stack([sx[ids] / sw[ids], sy[ids] / sw[ids]])
    bbox = stats[keep][:, :4].astype(int)
    return Centroids(xy, area[keep].astype(int), bbox, int(n - 1))
