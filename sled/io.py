"""File I/O of the sled: the alignment documents (the format and its core reader live in
core.sensors so the pipeline can read them without importing the simulator)."""
from __future__ import annotations

from pathlib import Path

from hdtsim.core.sensors import AlignmentRecord, read_alignment, write_alignment
from hdtsim.sled.alignment import BenchAlignment
from hdtsim.sled.earth import EARTH_RATE_RAD_S, Site


def alignment_record(alignment: BenchAlignment, site: Site, kind: str) -> AlignmentRecord:
    return AlignmentRecord(kind=kind, poses=alignment.as_dict(), site=site.describe(), T_ecef_mrf=site.T_ecef_mrf,
                           earth_rotation_angle_t0_rad=site.earth_rotation_angle_t0_rad(),
                           earth_rate_rad_s=EARTH_RATE_RAD_S)


def write_bench_alignment(path: Path | str, alignment: BenchAlignment, site: Site, kind: str) -> Path:
    """Write an alignment document ("exact" to truth/, "measured" to sensors/)."""
    return write_alignment(path, alignment_record(alignment, site, kind))


def read_bench_alignment(path: Path | str) -> BenchAlignment:
    return BenchAlignment.from_dict(read_alignment(path).poses)
