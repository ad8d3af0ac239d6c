"""sensors/survey.csv: what the surveyor measured with a total station, in the MRF (metres).

Columns kind,id,x_m,y_m,z_m,radius_m,sigma_m. Kinds: monument, track_marker (the rail centreline
points of the piecewise-linear track), board_corner (`<board>:<0..3>`), hemisphere (centre and
measured radius), light, ldm_range_centre. radius_m is empty where it does not apply.
The one reader and writer of the file: the target builder writes it, the pipeline reads it.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdtsim.core.rundir import write_text_atomic

SURVEY_FILE = "sensors/survey.csv"
SURVEY_COLUMNS = ("kind", "id", "x_m", "y_m", "z_m", "radius_m", "sigma_m")
SURVEY_KINDS = ("monument", "track_marker", "board_corner", "hemisphere", "light", "ldm_range_centre")


@dataclass(frozen=True)
class Survey:
    """One row per surveyed point, in the MRF (radius_m is NaN where it does not apply)."""

    kind: np.ndarray  # (N,) str
    id: np.ndarray  # (N,) str
    xyz_m: np.ndarray  # (N, 3)
    radius_m: np.ndarray  # (N,)
    sigma_m: np.ndarray  # (N,)

    def select(self, *kinds: str) -> "Survey":
        m = np.isin(self.kind, list(kinds))
        return Survey(self.kind[m], self.id[m], self.xyz_m[m], self.radius_m[m], self.sigma_m[m])

    def __len__(self) -> int:
        return len(self.kind)


def survey_csv_text(s: Survey) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SURVEY_COLUMNS)
    for k, i, p, r, sg in zip(s.kind, s.id, s.xyz_m, s.radius_m, s.sigma_m):
        w.writerow([k, i, f"{p[0]:.6f}", f"{p[1]:.6f}", f"{p[2]:.6f}", "" if np.isnan(r) else f"{r:.6f}",
                    f"{sg:.6f}"])
    return buf.getvalue()


def write_survey_csv(path: Path | str, s: Survey) -> Path:
    return write_text_atomic(path, survey_csv_text(s))


def read_survey_csv(path: Path | str) -> Survey:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no survey")
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0]) != SURVEY_COLUMNS:
        raise ValueError(f"{path}: expected header {','.join(SURVEY_COLUMNS)}")
    body = rows[1:]
    try:
        xyz = np.array([[float(r[2]), float(r[3]), float(r[4])] for r in body], float).reshape(-1, 3)
        radius = np.array([float(r[5]) if r[5] else np.nan for r in body], float)
        sigma = np.array([float(r[6]) for r in body], float)
    except (ValueError, IndexError) as exc:
        raise ValueError(f"{path}: malformed survey row ({exc})") from None
    return Survey(np.array([r[0] for r in body], dtype=object), np.array([r[1] for r in body], dtype=object),
                  xyz, radius, sigma)
