"""Light extraction from a digicam frame (paper: "Truth Attitude Generation").

threshold (254 dN for HDT1B) -> binary image -> connected components -> reject components whose
bounding-box width/height ratio lies outside [0.75, 1.25] (overlapping lights, stray light) ->
centroid of each remaining component, labelled in raster-scan order (the order of each
component's first pixel in a row-major scan, which is the order OpenCV's labelling assigns).
Each kept component also carries its central second moments (pixels as unit squares: + 1/12), which
the optional merged-blob rule (pipeline.digicam.merged_blob_mask) compares with one light's blob.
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
    # (M, 3) central second moments of each component's pixels (mu20, mu02, mu11: px^2), for the
    # merged-blob rule (pipeline.digicam.merged_blob_mask)
    moments_px2: np.ndarray | None = None
    # (area, (left, top, width, height)) of the frame's largest component before any test (image
    # coordinates; (0, (0, 0, 0, 0)) when there is none): the LED blob where the LED's threshold and
    # connectivity are the lights' (chain.frame_centroids), so the frame is labelled once, not twice
    largest_blob: tuple[int, tuple[int, int, int, int]] | None = None

    def __len__(self) -> int:
        return len(self.xy_px)


def _nonzero_bbox(binary: np.ndarray) -> tuple[int, int, int, int] | None:
    """(r0, r1, c0, c1): the bounding box of a 2-D mask's non-zero pixels (None: all zero)."""
    rows = np.flatnonzero(binary.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(binary.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def connected_components(binary: np.ndarray, connectivity: int = 8
                         ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]:
    """cv2.connectedComponentsWithStats of a binary image, computed on the bounding box of its
    non-zero pixels only (a night frame is mostly black): (n, labels of the box, stats, centroids,
    (r0, c0) the box's origin). Rows 1.. of stats and centroids are exactly the whole image's
    (the box starts on an even row and column, so OpenCV's 2x2-block scan, whose order is the labels'
    order, is the whole image's; image coordinates; a centroid is the component's integer coordinate
    sum over its area, as OpenCV divides it); row 0, the background, is the box's."""
    box = _nonzero_bbox(binary)
    if box is None:
        return 1, np.zeros((0, 0), np.int32), np.zeros((1, 5), np.int32), np.zeros((1, 2)), (0, 0)
    r0, r1, c0, c1 = box
    r0, c0 = r0 - r0 % 2, c0 - c0 % 2  # OpenCV labels 2x2 blocks in raster order: keep the image's block grid
    n, labels, stats, cents = cv2.connectedComponentsWithStats(np.ascontiguousarray(binary[r0:r1, c0:c1]),
                                                               connectivity=connectivity)
    stats = stats.copy()
    stats[1:, cv2.CC_STAT_LEFT] += c0
    stats[1:, cv2.CC_STAT_TOP] += r0
    area = stats[1:, cv2.CC_STAT_AREA].astype(np.float64)
    cents = cents.copy()
    for k, off in ((0, c0), (1, r0)):  # the box's coordinate sums (exact integers), shifted
        sums = np.rint(cents[1:, k] * area)
        cents[1:, k] = (sums + off * area) / area
    return n, labels, stats, cents, (r0, c0)


def extract_centroids(image: np.ndarray, cfg: CentroidConfig = CentroidConfig()) -> Centroids:
    """Centroids of the lights in one 8-bit frame (grey or colour: colour is reduced to its max channel)."""
    img = np.asarray(image)
    if img.ndim == 3:
        img = img.max(axis=2)
    binary = (img >= cfg.threshold_dn).astype(np.uint8)
    n, labels, stats, cents, (r0, c0) = connected_components(binary, cfg.connectivity)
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
        xy = _intensity_centroids(img[r0:r0 + labels.shape[0], c0:c0 + labels.shape[1]], labels, n,
                                  np.nonzero(keep)[0] + 1, r0, c0)
    bbox = stats[keep][:, :4].astype(int)
    mom = component_moments(labels, n, np.nonzero(keep)[0] + 1) if keep.any() else np.zeros((0, 3))
    largest = (0, (0, 0, 0, 0))
    if len(area):
        k = int(np.argmax(area))
        l, t, bw, bh, a = (int(v) for v in stats[k, :5])
        largest = (a, (l, t, bw, bh))
    return Centroids(xy, area[keep].astype(int), bbox, int(n - 1), mom, largest)


def _component_pixels(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(label, row, col) of every non-background pixel of a label image, in raster (row-major) order."""
    rows, cols = np.nonzero(labels)
    return labels[rows, cols], rows, cols


def component_moments(labels: np.ndarray, n: int, ids: np.ndarray) -> np.ndarray:
    """(len(ids), 3) central second moments (mu20, mu02, mu11, px^2) of the pixels of components `ids`
    of a label image (translation-invariant: the label box's own coordinates serve).
    One np.bincount pass per sum over the frame's component pixels only (a night frame is mostly
    background): each component's pixels are summed in the same raster order as over the whole label
    image, so the sums are bit-identical to that (background pixels only ever added to label 0)."""
    lab, rows, cols = _component_pixels(labels)
    x, y = cols.astype(float), rows.astype(float)
    cnt = np.bincount(lab, minlength=n)[ids].astype(float)
    sx, sy, sxx, syy, sxy = (np.bincount(lab, v, minlength=n)[ids] for v in (x, y, x * x, y * y, x * y))
    mx, my = sx / cnt, sy / cnt
    return np.column_stack([sxx / cnt - mx * mx + 1.0 / 12, syy / cnt - my * my + 1.0 / 12, sxy / cnt - mx * my])


def major_moment(moments_px2: np.ndarray) -> np.ndarray:
    """(M,) the larger eigenvalue of each [[mu20, mu11], [mu11, mu02]]."""
    m = np.asarray(moments_px2, float).reshape(-1, 3)
    a, b, c = m[:, 0], m[:, 1], m[:, 2]
    return 0.5 * (a + b) + np.sqrt(0.25 * (a - b) ** 2 + c * c)


def _intensity_centroids(img: np.ndarray, labels: np.ndarray, n: int, ids: np.ndarray, r0: int, c0: int) -> np.ndarray:
    """Intensity-weighted centroids (image coordinates) of components `ids` of a box's labels (the box
    at (r0, c0) of the image): per component, the same sums in the same (raster) order as over the
    whole image, so the result is the whole image's (summed over the component pixels only)."""
    lab, rows, cols = _component_pixels(labels)
    wts = img[rows, cols].astype(float)
    sw = np.bincount(lab, wts, minlength=n)
    sx = np.bincount(lab, wts * (cols + c0), minlength=n)
    sy = np.bincount(lab, wts * (rows + r0), minlength=n)
    return np.column_stack([sx[ids] / sw[ids], sy[ids] / sw[ids]])
