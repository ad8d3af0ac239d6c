"""File I/O of the LIDAR: the run directory's tables and LAS 1.4 export (laspy)."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from hdtsim.core.frames import Pose
from hdtsim.core.lidar_schema import (LIDAR_FILE, LIDAR_PARTS_TRUTH_FILE, LIDAR_RETURNS_TRUTH_FILE, LIDAR_SCHEMA,
                                      LIDAR_TRUTH_FILE, LIDAR_TRUTH_SCHEMA, LIDAR_PARTS_TRUTH_SCHEMA,
                                      LIDAR_RETURNS_TRUTH_SCHEMA, LIDAR_WAVEFORM_TX_FILE, LIDAR_WAVEFORM_TX_SCHEMA,
                                      LIDAR_WAVEFORMS_FILE, LIDAR_WAVEFORMS_SCHEMA)
from hdtsim.core.rundir import RunDir, atomic_path, write_bytes_atomic
from hdtsim.core.schemas import _to_arrow, read_table, write_table

# Rows per Parquet row group of the streamed LIDAR tables. A table of at most this many rows is one
# row group, byte-identical to core.schemas.write_table of the whole table (every shipped scenario,
# hdt1b included: <= 70 000 rows per table); longer scans get row groups of exactly this many rows
# (the last one shorter), whatever the batching. Pending rows of a table are at most this many plus
# one batch, so a scan's memory is bounded by this and the batch size, not by the scan's length.
ROW_GROUP_ROWS = 131072
WAVEFORM_ROW_GROUP_PULSES = ROW_GROUP_ROWS  # the waveform table: one row group per scan batch (append_ragged)


def _empty(schema) -> dict[str, np.ndarray]:
    def empty(dtype: str):
        if dtype.startswith("list<"):
            return np.zeros(1, np.int64), np.zeros(0, dtype[5:-1])
        return np.zeros(0, dtype=dtype if dtype != "str" else object)

    return {c.name: empty(c.dtype) for c in schema.columns}


def write_lidar_record(run: RunDir, rec, metadata: dict[str, str] | None = None) -> list[str]:
    """sensors/lidar.parquet and truth/lidar_{truth,returns_truth,truth_parts}.parquet."""
    run.create()
    out = []
    for rel, schema, data in ((LIDAR_FILE, LIDAR_SCHEMA, rec.returns), (LIDAR_TRUTH_FILE, LIDAR_TRUTH_SCHEMA, rec.truth),
                              (LIDAR_RETURNS_TRUTH_FILE, LIDAR_RETURNS_TRUTH_SCHEMA, rec.returns_truth),
                              (LIDAR_PARTS_TRUTH_FILE, LIDAR_PARTS_TRUTH_SCHEMA, rec.parts_truth)):
        write_table(run.root / rel, schema, data or _empty(schema), extra_metadata=metadata)
        out.append(rel)
    return out


TABLES = ("returns", "truth", "returns_truth", "parts_truth")


def _table_files():
    return {"returns": (LIDAR_FILE, LIDAR_SCHEMA), "truth": (LIDAR_TRUTH_FILE, LIDAR_TRUTH_SCHEMA),
            "returns_truth": (LIDAR_RETURNS_TRUTH_FILE, LIDAR_RETURNS_TRUTH_SCHEMA),
            "parts_truth": (LIDAR_PARTS_TRUTH_FILE, LIDAR_PARTS_TRUTH_SCHEMA)}


class _StreamedTable:
    """One table written while the scan runs: batches are appended, and every ROW_GROUP_ROWS rows
    go out as one row group (pyarrow.parquet.ParquetWriter, the same properties as write_table)."""

    def __init__(self, path: Path, schema, metadata: dict[str, str] | None, rows: int):
        import pyarrow.parquet as pq

        self.schema, self.rows = schema, rows
        self._ctx = atomic_path(path)
        self._tmp = self._ctx.__enter__()
        empty = self._arrow(_empty(schema), metadata)
        self._meta = empty.schema.metadata
        self._writer = pq.ParquetWriter(self._tmp, empty.schema, compression="zstd", write_statistics=False)
        self._empty = empty
        self._pending: list[dict[str, np.ndarray]] = []
        self._n_pending = 0
        self.n_rows = 0

    def _arrow(self, data, metadata):
        """As core.schemas.write_table builds the table it writes (units and the run's metadata)."""
        table = _to_arrow(self.schema, data)
        if metadata:
            meta = dict(table.schema.metadata or {})
            meta.update({f"hdtsim.{k}".encode(): str(v).encode() for k, v in metadata.items()})
            table = table.replace_schema_metadata(meta)
        return table

    def append_ragged(self, pulse, t_s, offsets, bins, power_w) -> None:
        """Rows of the waveform table, written as they come (one row group per call: the list columns
        are not re-chunked)."""
        n = np.diff(offsets)
        self._writer.write_table(_to_arrow(self.schema, {
            "pulse": pulse, "t_s": t_s, "n_samples": n.astype(np.int32),
            "range_bin": (offsets - offsets[0], bins), "power_w": (offsets - offsets[0], power_w),
        }).replace_schema_metadata(self._meta))
        self.n_rows += len(n)

    def append(self, chunk: dict[str, np.ndarray]) -> None:
        n = len(next(iter(chunk.values()))) if chunk else 0
        if n == 0:
            return
        self._pending.append(chunk)
        self._n_pending += n
        if self._n_pending >= self.rows:
            self._flush(final=False)

    def _flush(self, final: bool) -> None:
        if not self._pending:
            return
        data = {k: np.concatenate([c[k] for c in self._pending]) for k in self._pending[0]}
        self._pending = []  # the chunks go before the row group is encoded: their rows are in `data`
        n = self._n_pending
        full = n if final else (n // self.rows) * self.rows
        if full:
            head = {k: v[:full] for k, v in data.items()} if full < n else data
            self._writer.write_table(_to_arrow(self.schema, head).replace_schema_metadata(self._meta),
                                     row_group_size=self.rows)
            self.n_rows += full
        rest = n - full
        self._pending = [{k: v[full:].copy() for k, v in data.items()}] if rest else []
        self._n_pending = rest

    def close(self) -> None:
        self._flush(final=True)
        if self.n_rows == 0:  # as write_table of an empty table
            self._writer.write_table(self._empty)
        self._writer.close()
        self._ctx.__exit__(None, None, None)

    def abort(self, exc: BaseException | None = None) -> None:
        try:
            self._writer.close()
        finally:
            self._ctx.__exit__(type(exc) if exc else RuntimeError, exc, None)


class LidarTableWriter:
    """The four LIDAR tables of a run directory, written while the scan runs (simulate_scan's
    `sink`): `write(returns, truth, returns_truth, parts_truth)` per batch, then `close()`. Each file
    is written to a temporary beside its final path and renamed on close; `abort()` leaves none."""

    def __init__(self, run: RunDir, metadata: dict[str, str] | None = None, rows: int | None = None,
                 waveforms=None):
        """waveforms: the LidarConfig when lidar.write_waveforms (sensors/lidar_waveforms.parquet, fed by
        `self.waveforms(...)`, and sensors/lidar_waveform_tx.parquet), else None."""
        run.create()
        self.run = run
        self.files = [rel for rel, _ in _table_files().values()]
        self._tables: dict[str, _StreamedTable] = {}
        self._wave_cfg = waveforms
        try:
            for name, (rel, schema) in _table_files().items():
                self._tables[name] = _StreamedTable(run.root / rel, schema, metadata, rows or ROW_GROUP_ROWS)
            if waveforms is not None:
                from hdtsim.lidarsim.waveform_out import waveform_metadata

                self._tables["waveforms"] = _StreamedTable(run.root / LIDAR_WAVEFORMS_FILE, LIDAR_WAVEFORMS_SCHEMA,
                                                           {**(metadata or {}), **waveform_metadata(waveforms)},
                                                           WAVEFORM_ROW_GROUP_PULSES)
                self.files += [LIDAR_WAVEFORMS_FILE, LIDAR_WAVEFORM_TX_FILE]
        except BaseException as exc:
            self.abort(exc)
            raise

    def __call__(self, returns, truth, returns_truth, parts_truth) -> None:
        for name, chunk in zip(TABLES, (returns, truth, returns_truth, parts_truth)):
            self._tables[name].append(chunk)

    def waveforms(self, pulse, t_s, offsets, bins, power_w) -> None:
        """One batch's recorded waveforms (scan.simulate_scan's waveform_sink): pulse i's samples are
        bins/power_w[offsets[i]:offsets[i + 1]]."""
        self._tables["waveforms"].append_ragged(pulse, t_s, offsets, bins, power_w)

    def close(self) -> list[str]:
        for t in self._tables.values():
            t.close()
        if self._wave_cfg is not None:
            from hdtsim.lidarsim.waveform_out import transmitted_pulse

            write_table(self.run.root / LIDAR_WAVEFORM_TX_FILE, LIDAR_WAVEFORM_TX_SCHEMA,
                        transmitted_pulse(self._wave_cfg))
        return self.files

    def abort(self, exc: BaseException | None = None) -> None:
        for t in self._tables.values():
            try:
                t.abort(exc)
            except Exception:
                pass


def read_waveforms(run_or_path) -> dict:
    """sensors/lidar_waveforms.parquet: pulse, t_s, n_samples and, for the list columns, (offsets, flat)
    pairs: pulse i's samples are range_bin[1][off[i]:off[i + 1]], power_w[1][...]; plus the metadata
    (bin_m, bin_ns, ...) under "metadata"."""
    from hdtsim.core.schemas import read_table_metadata

    p = Path(run_or_path)
    if p.is_dir():
        p = p / LIDAR_WAVEFORMS_FILE
    out = read_table(p, LIDAR_WAVEFORMS_SCHEMA)
    out["metadata"] = read_table_metadata(p)
    return out


def read_lidar(run_or_path) -> dict[str, np.ndarray]:
    p = Path(run_or_path)
    if p.is_dir():
        p = p / LIDAR_FILE
    return read_table(p, LIDAR_SCHEMA)


PoseFn = Callable[[np.ndarray], Pose]

# the LAS 1.4 extra bytes of every point (name, numpy type, description); docs/formats.md
LAS_EXTRA_BYTES = (
    ("part_id", np.uint32, "part of most of the echo power"),
    ("range_m", np.float64, "measured range (m)"),
    ("echo_width_m", np.float64, "echo FWHM (m); NaN: not measured"),
    ("pulse_id", np.uint64, "pulse number (lidar.parquet)"),
)


def las_points(returns: dict[str, np.ndarray], returns_truth: dict[str, np.ndarray], *, las_frame: str = "mrf",
               pose_fn: PoseFn | None = None, site=None, frame: int | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """The coordinates of the LAS file and which returns it holds: (p (n, 3), mask, crs info).
    las_frame "lidar": the recorded points in the LIDAR frame L (each frame seen from where the LIDAR
    was); "mrf": placed in the MRF pulse by pulse with `pose_fn(t) -> Pose R_mrf_lidar / t_mrf_lidar`;
    "utm": the MRF points in the UTM zone of `site` (sled.earth.Site) with ellipsoidal heights."""
    from hdtsim.lidarsim import las_meta

    if las_frame not in las_meta.LAS_FRAMES:
        raise ValueError(f"las_frame must be one of {list(las_meta.LAS_FRAMES)}, not {las_frame!r}")
    n = len(returns["t_s"])
    if len(returns_truth.get("pulse", ())) != n or (n and not np.array_equal(returns_truth["pulse"], returns["pulse"])):
        raise ValueError("returns_truth must hold one row per return, in the order of the returns table")
    m = np.ones(n, bool) if frame is None else returns["frame"] == frame
    p = np.column_stack([returns["x_l_m"][m], returns["y_l_m"][m], returns["z_l_m"][m]])
    info = {"frame": las_frame}
    if las_frame == "lidar":
        info.update(name=las_meta.LIDAR_CRS_NAME, wkt=las_meta.wkt_lidar())
        return p, m, info
    if pose_fn is None:
        raise ValueError(f"las_frame {las_frame!r} needs the LIDAR pose (pose_fn)")
    if len(p):
        pose = pose_fn(returns["t_s"][m])
        p = pose.rotation.apply(p) + pose.translation_m
    if las_frame == "mrf":
        info.update(name=las_meta.MRF_CRS_NAME, wkt=las_meta.wkt_mrf())
        return p, m, info
    if site is None:
        raise ValueError("las_frame 'utm' needs the site's geodetic origin (sled.site)")
    p, epsg = las_meta.mrf_to_utm(p, site)
    info.update(name=f"EPSG:{epsg}", epsg=epsg, wkt=las_meta.wkt_utm(epsg))
    return p, m, info


def las_data(returns: dict[str, np.ndarray], returns_truth: dict[str, np.ndarray], part_kind: dict[int, str],
             timing: dict, *, las_frame: str = "mrf", pose_fn: PoseFn | None = None, site=None,
             frame: int | None = None, waveforms: dict | None = None, scale_m: float = 0.001,
             software: str | None = None):
    """The LAS 1.4 point format 6 file (laspy.LasData) of the record (or one frame):
    - coordinates in `las_frame` (las_points), 1 mm scale, offsets at the whole metres below the cloud;
    - header: generating software `software` (default "hdtsim <installed version>"), system "hdtsim simulation", creation date the GPS day
      of the record, global encoding: WKT bit set, GPS time type bit clear (GPS week time);
    - VLRs: the OGC WKT coordinate system (LASF_Projection 2112) and a text record (hdtsim 1) with the
      GPS week, the intensity scale and the class table;
    - per point: gps_time (GPS week seconds), intensity (W / w_per_dn, the brightest return 65535),
      return number / number of returns, classification (the part kind, las_meta.CLASS_OF_KIND),
      point_source_id = frame, scan_angle = encoder azimuth (0.006 deg units), scanner channel 0;
      extra bytes part_id, range_m, echo_width_m (the echo's FWHM in range measured on the recorded
      waveform, `waveforms` = read_waveforms(run); NaN without), pulse_id.
    Returns (LasData, facts dict)."""
    import json

    import laspy

    from hdtsim.core.rundir import package_versions
    from hdtsim.lidarsim import las_meta

    p, m, crs = las_points(returns, returns_truth, las_frame=las_frame, pose_fn=pose_fn, site=site, frame=frame)
    fmt = 6 if waveforms is None else 9
    power = returns["intensity_w"][m]
    iscale = las_meta.IntensityScale.for_powers(power)
    part = np.asarray(returns_truth["part_id"], np.int64)[m]
    hdr = laspy.LasHeader(point_format=fmt, version="1.4")
    hdr.generating_software = software or f"hdtsim {package_versions(('hdtsim',))['hdtsim']}"
    hdr.system_identifier = "hdtsim simulation"
    hdr.creation_date = las_meta.record_date(timing)
    hdr.global_encoding.gps_time_type = laspy.header.GpsTimeType.WEEK_TIME
    hdr.global_encoding.wkt = True
    hdr.scales = np.array([scale_m] * 3)
    hdr.offsets = np.floor(p.min(axis=0)) if len(p) else np.zeros(3)
    hdr.add_extra_dims([laspy.ExtraBytesParams(name=n, type=t, description=d) for n, t, d in LAS_EXTRA_BYTES])
    classes = las_meta.class_table(part_kind)
    facts = {"frame": crs["frame"], "crs": crs["name"], "gps_week": int(timing["gps_week"]),
             "gps_time": "GPS seconds of week (global encoding bit 0 clear)",
             "intensity_w_per_dn": iscale.w_per_dn, "classes": {str(k): v for k, v in classes.items()},
             "n_points": int(len(p)), "units": "m"}
    hdr.vlrs.append(laspy.vlrs.known.WktCoordinateSystemVlr(crs["wkt"]))
    hdr.vlrs.append(laspy.VLR(user_id="hdtsim", record_id=1, description="hdtsim record metadata (JSON)",
                              record_data=json.dumps(facts, sort_keys=True).encode()))
    las = laspy.LasData(hdr)
    las.x, las.y, las.z = p[:, 0], p[:, 1], p[:, 2]
    las.gps_time = las_meta.gps_week_seconds(returns["t_s"][m], timing)
    las.intensity = iscale.dn(power)
    las.return_number = np.clip(returns["return_number"][m], 1, 15).astype(np.uint8)
    las.number_of_returns = np.clip(returns["number_of_returns"][m], 1, 15).astype(np.uint8)
    las.classification = las_meta.classification(part, part_kind)
    las.point_source_id = (returns["frame"][m] % 65536).astype(np.uint16)
    las.scan_angle = np.clip(np.round(np.rad2deg(returns["az_enc_rad"][m]) / 0.006), -30000, 30000).astype(np.int16)
    las.part_id = part.astype(np.uint32)
    las.range_m = returns["range_m"][m]
    if waveforms is None:
        las.echo_width_m = np.full(len(p), np.nan)
    else:
        from hdtsim.lidarsim.waveform_out import echo_width_m

        off, bins = waveforms["range_bin"]
        las.echo_width_m = echo_width_m(returns["pulse"][m], returns["range_m"][m], waveforms["pulse"], off, bins,
                                        waveforms["power_w"][1], float(waveforms["metadata"]["bin_m"]))
    las.pulse_id = returns["pulse"][m].astype(np.uint64)
    if waveforms is not None:
        facts["wdp"] = _waveform_packets_into(las, returns, returns_truth, m, p, waveforms, las_frame=las_frame,
                                              pose_fn=pose_fn, site=site, frame=frame)
    return las, facts


def _waveform_packets_into(las, returns, returns_truth, m, p, waveforms, **frame_kw) -> dict:
    """Point format 9's wave-packet fields and descriptor (index 1) for `waveforms`; returns the .wdp
    payload (bytes, under "bytes") and its facts. The packet of point i starts at byte 60 + i * size of
    the .wdp (after its EVLR header); sample k is at range (first_bin + k) * bin_m; the return point
    is return_point_wave_location ps after the first sample; (x_t, y_t, z_t) is the beam direction in
    the file's frame times c / 2 per ps (two-way), so X = X0 + t x_t for t ps after the return point."""
    import laspy

    from hdtsim.lidarsim import waveform_out as wo

    bin_m_ = float(waveforms["metadata"]["bin_m"])
    bin_ps = float(waveforms["metadata"]["bin_ns"]) * 1000.0
    off, bins = waveforms["range_bin"]
    pk, first = wo.waveform_packets(returns["pulse"][m], returns["range_m"][m], waveforms["pulse"], off, bins,
                                    waveforms["power_w"][1], bin_m_)
    lo = min(float(pk.min(initial=0.0)), 0.0)  # receiver noise goes below 0 W: the digitizer offset
    gain = max((float(pk.max(initial=0.0)) - lo) / 65535.0, 1e-15)
    dn = np.round((pk - lo) / gain).astype("<u2")
    size = wo.WDP_SAMPLES * 2
    n = len(p)
    desc = laspy.vlrs.known.WaveformPacketVlr(100, description="hdtsim receive waveform")
    desc.parsed_record = laspy.vlrs.known.WaveformPacketStruct(16, 0, wo.WDP_SAMPLES, int(round(bin_ps)), gain, lo)
    las.header.vlrs.append(desc)
    las.header.global_encoding.waveform_data_packets_external = True
    las.wavepacket_index = np.ones(n, np.uint8)
    las.wavepacket_offset = (wo.WDP_HEADER_BYTES + np.arange(n, dtype=np.uint64) * size).astype(np.uint64)
    las.wavepacket_size = np.full(n, size, np.uint32)
    las.return_point_wave_location = ((returns["range_m"][m] / bin_m_ - first) * bin_ps).astype(np.float32)
    # the beam direction in the file's frame: the recorded point 1 m further along its ray, placed alike
    r_l = np.column_stack([returns["x_l_m"], returns["y_l_m"], returns["z_l_m"]])
    far = {**returns, **dict(zip(("x_l_m", "y_l_m", "z_l_m"),
                                 (r_l * (1.0 + 1.0 / np.maximum(returns["range_m"], 1e-9))[:, None]).T))}
    p2, _, _ = las_points(far, returns_truth, **frame_kw)
    per_ps = (p2 - p) * (299_792_458.0 * 1e-12 / 2.0)  # (m per m of range) * (m of range per ps)
    las.x_t, las.y_t, las.z_t = (per_ps[:, k].astype(np.float32) for k in range(3))
    head = (b"\0\0" + b"LASF_Spec".ljust(16, b"\0") + (65535).to_bytes(2, "little")
            + int(n * size).to_bytes(8, "little") + b"hdtsim waveform packets".ljust(32, b"\0"))
    assert len(head) == wo.WDP_HEADER_BYTES
    return {"bytes": head + dn.tobytes(), "samples_per_packet": wo.WDP_SAMPLES, "sample_spacing_ps": bin_ps,
            "digitizer_gain_w_per_dn": gain, "digitizer_offset_w": lo}


def write_las(path: Path | str, returns: dict[str, np.ndarray], returns_truth: dict[str, np.ndarray],
              part_kind: dict[int, str], timing: dict, **kw) -> dict:
    """Write las_data(...) as LAS 1.4 (atomic); returns its facts (frame, CRS, intensity scale, classes)."""
    las, facts = las_data(returns, returns_truth, part_kind, timing, **kw)
    wdp = facts.pop("wdp", None)
    if wdp is not None:  # point format 9: the waveform packets in the .wdp beside the .las
        write_bytes_atomic(Path(path).with_suffix(".wdp"), wdp.pop("bytes"))
        facts["wdp"] = {"file": Path(path).with_suffix(".wdp").name, **wdp}
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        las.write(f)
    return facts
