"""The cache of the calibration views' noise-free radiance (render.calibration).

A view's radiance (the back-lit board through the lens, before the PSF and the noise) is a pure
function of the camera, the board, its pose and the sub-pixel sampling, and of the renderer. The
board poses come from the run seed's stream `digicam.calibration`, so the cases of a campaign that
share a seed and a camera (the sweep points of one repetition, a regression run against its
baseline, a rerun) render the same views: they are rendered once, stored under
`$HDTSIM_CACHE/digicam_calibration/<key>.npy.z` (default `~/.cache/hdtsim`, beside the target cache)
and kept in the process for its next case; the noise is drawn afresh per run from its own stream,
so the recorded images are the same bytes as without the cache (test).

`key` is the SHA-256 of every input: the camera model's values, the board and sampling fields of the
calibration configuration, every view's pose (float64, exact), the Mitsuba and Dr.Jit versions, the
variant, RENDER_VERSION (bumped whenever render_board_radiance's output changes) and the source of the
modules that make it (_CODE_MODULES). An entry is
the (views, H, W) float32 array as a .npy, zlib level 1 (16 hdt1b views: 22 MB -> 0.37 MB, 40 ms
each way). At most MAX_ENTRIES files are kept (the least recently used are removed); an unreadable
or mismatched entry is a miss and is rewritten.
"""
from __future__ import annotations

import dataclasses
import io
import os
import zlib
from pathlib import Path

import numpy as np

from hdtsim.core.config import content_hash
from hdtsim.core.rundir import write_bytes_atomic

FORMAT = "hdtsim.digicam_calibration_radiance/1"
RENDER_VERSION = 1  # bump when render.calibration.render_board_radiance's output changes
MAX_ENTRIES = 64  # files on disk (~0.4 MB each for hdt1b)
MEMORY_ENTRIES = 4  # compressed entries kept in the process
SUBDIR = "digicam_calibration"
_MEMORY: dict[str, bytes] = {}
# the calibration fields the radiance depends on (the survey sigmas, the view count and the pose
# ranges act through the views themselves, which are in the key)
BOARD_FIELDS = ("squares_x", "squares_y", "square_m", "samples_axis", "white_radiance_w_per_m2_sr",
                "black_radiance_w_per_m2_sr")


def cache_dir() -> Path:
    return Path(os.environ.get("HDTSIM_CACHE") or Path.home() / ".cache" / "hdtsim") / SUBDIR


# the modules whose code makes the radiance (the board's rays, the lens model, the render): their source
# is part of the key, so an upgrade that changes them without a RENDER_VERSION bump misses, not reuses
_CODE_MODULES = ("hdtsim.render.calibration", "hdtsim.render.camera_model", "hdtsim.render.digicam",
                 "hdtsim.render.digicam_cache")
_CODE_HASH: list[str] = []


def _code_hash() -> str:
    if not _CODE_HASH:
        import hashlib
        import importlib

        h = hashlib.sha256()
        for name in _CODE_MODULES:
            src = getattr(importlib.import_module(name), "__file__", None)
            h.update(name.encode() + (Path(src).read_bytes() if src else b""))
        _CODE_HASH.append(h.hexdigest()[:16])
    return _CODE_HASH[0]


def radiance_key(cam, cal_cfg, views) -> str:
    """The content key of the radiance of `views` (render.calibration.BoardView) seen by `cam`."""
    import drjit as dr

    from hdtsim.render.variant import mitsuba

    mi = mitsuba()
    cam_values = [np.asarray(v, float).tolist() if isinstance(v, (tuple, list, np.ndarray)) else v
                  for v in dataclasses.astuple(cam)]
    return content_hash({
        "format": FORMAT, "render_version": RENDER_VERSION, "code": _code_hash(), "mitsuba": mi.__version__,
        "drjit": dr.__version__,
        "variant": mi.variant(), "camera": cam_values,
        "board": {k: getattr(cal_cfg, k) for k in BOARD_FIELDS},
        "views": [[np.asarray(v.R_cam_board.as_quat(), float).tolist(), np.asarray(v.t_cam_board_m, float).tolist()]
                  for v in views]})


def _decode(blob: bytes, shape: tuple[int, ...]) -> np.ndarray | None:
    try:
        arr = np.load(io.BytesIO(zlib.decompress(blob)), allow_pickle=False)
    except Exception:  # truncated, corrupt or foreign: a miss
        return None
    if arr.dtype != np.float32 or arr.shape != tuple(shape):
        return None
    return arr


def load(key: str, shape: tuple[int, ...]) -> np.ndarray | None:
    """The cached radiance (views, H, W) float32 of `key`, or None."""
    blob = _MEMORY.get(key)
    if blob is None:
        path = cache_dir() / f"{key}.npy.z"
        try:
            blob = path.read_bytes()
            os.utime(path)  # recently used
        except OSError:
            return None
    arr = _decode(blob, shape)
    if arr is not None:
        _remember(key, blob)
    return arr


def store(key: str, radiance: np.ndarray) -> None:
    """Keep `radiance` under `key` (in the process and on disk; a disk that cannot be written only
    loses the cache)."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(radiance, np.float32), allow_pickle=False)
    blob = zlib.compress(buf.getvalue(), 1)
    _remember(key, blob)
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(folder / f"{key}.npy.z", blob)
        _evict(folder)
    except OSError:
        pass


def _remember(key: str, blob: bytes) -> None:
    _MEMORY.pop(key, None)
    while len(_MEMORY) >= MEMORY_ENTRIES:
        _MEMORY.pop(next(iter(_MEMORY)))
    _MEMORY[key] = blob


def _evict(folder: Path) -> None:
    """Remove the least recently used entries beyond MAX_ENTRIES (another process may remove them first)."""
    entries = []
    for p in folder.glob("*.npy.z"):
        try:
            entries.append((p.stat().st_mtime, p))
        except OSError:
            continue
    for _, p in sorted(entries)[: max(0, len(entries) - MAX_ENTRIES)]:
        try:
            p.unlink()
        except OSError:
            pass
