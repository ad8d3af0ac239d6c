"""File I/O of the digicam: PNG frames, optional float EXR, frames.parquet, the truth table and the
calibration board's description. Every write is atomic (core.rundir)."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import cv2
import numpy as np

from hdtsim.core.digicam_schema import (BOARD_FORMAT, BOARD_JSON, CALIBRATION_DIR, DIGICAM_DIR, DIGICAM_FRAMES,
                                 DIGICAM_TRUTH, FRAME_NAME)
from hdtsim.core.rundir import RunDir, atomic_path, write_bytes_atomic, write_json_atomic
from hdtsim.core.schemas import read_table, write_table


PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 3, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE,
              cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]  # night frames: long runs of the black level


def png_bytes(image_u8: np.ndarray) -> bytes:
    """Lossless PNG bytes (deterministic: same image, same bytes). No row filter and zlib's RLE
    strategy: 2x faster than the adaptive filters on night frames, and smaller."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image_u8, np.uint8), PNG_PARAMS)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def write_png(path: Path | str, image_u8: np.ndarray) -> Path:
    return write_bytes_atomic(path, png_bytes(image_u8))


def read_png(path: Path | str) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(path)
    return img


def write_exr(path: Path | str, image: np.ndarray, channel: str = "Y") -> Path:
    """A single-channel float32 OpenEXR image (ZIP compression)."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, {channel: np.ascontiguousarray(image, np.float32)}) as f:
            f.write(str(tmp))
    return Path(path)


def digicam_dir(run: RunDir) -> Path:
    return run.sensors / DIGICAM_DIR


def frame_path(run: RunDir, k: int) -> Path:
    return digicam_dir(run) / FRAME_NAME.format(k)


def write_frames_table(run: RunDir, n_frames: int, meta: Mapping[str, Any]) -> Path:
    idx = np.arange(n_frames, dtype=np.int64)
    return write_table(digicam_dir(run) / "frames.parquet", DIGICAM_FRAMES,
                       {"frame_index": idx, "file": [FRAME_NAME.format(k) for k in idx]},
                       {k: str(v) for k, v in meta.items()})


def read_frames_table(run: RunDir) -> dict[str, np.ndarray]:
    return read_table(digicam_dir(run) / "frames.parquet", DIGICAM_FRAMES)


def write_truth_table(run: RunDir, cols: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> Path:
    return write_table(run.truth / "digicam_truth.parquet", DIGICAM_TRUTH, cols, {k: str(v) for k, v in meta.items()})


def read_truth_table(run: RunDir) -> dict[str, np.ndarray]:
    return read_table(run.truth / "digicam_truth.parquet", DIGICAM_TRUTH)


def write_calibration(run: RunDir, images: list[np.ndarray], board: Mapping[str, Any]) -> list[Path]:
    folder = digicam_dir(run) / CALIBRATION_DIR
    out = [write_png(folder / f"{i:02d}.png", img) for i, img in enumerate(images)]
    out.append(write_json_atomic(folder / BOARD_JSON, {"format": BOARD_FORMAT, **board}))
    return out
