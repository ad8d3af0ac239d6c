"""validation/report.html: a self-contained report of one run for a reviewer who never ran the tool,
with the paper's figures from this run and a table of this run's results beside the paper's."""
from __future__ import annotations

from typing import Any

import numpy as np

from hdtsim.validation.figures import (maps_figures, point_cloud_figure, residual_histograms_figure,
                                       safe_map_3d_figure, safe_map_with_hazards_figure, target_wireframe_mrf,
                                       trajectories_3d_figure, trajectories_figure, trajectory_errors_figure)
from hdtsim.validation.html import FigurePool, FigureSeriesJob, HtmlReport, Mark, Reason
from hdtsim.validation.validate import Validation
from hdtsim.validation.verdicts import Judgement, judge


def judgement_of(metrics: dict[str, Any], config: dict[str, Any] | None = None) -> Judgement:
    """The verdicts metrics.json holds (validation.stage writes them), else judged now with the
    default bands (a Validation built outside the stage)."""
    if isinstance(metrics.get("verdicts"), dict) and "rows" in metrics["verdicts"]:
        return Judgement.from_json(metrics["verdicts"])
    return judge(metrics, config or {})


def verdict_rows(j: Judgement, section: str) -> list[list[Any]]:
    """The rows of one section: quantity, the paper's value, this run's, the mark, the reason."""
    return [[v.label + (f" ({v.unit})" if v.unit else ""), v.paper or "–", v.value, Mark(v.status), Reason(v.reason)]
            for v in j.by_section(section)]


def add_banner(rep: HtmlReport, j: Judgement) -> None:
    """The summary banner: counts equal metrics.json's verdicts.counts; the chosen sites first."""
    sites = [(v.status, v.label[0].upper() + v.label[1:], v.reason) for v in j.by_section("site")]
    lines = [(v.status, f"{v.label}: {v.reason}") for v in j.verdicts if v.status != "pass" and v.section != "site"]
    rep.banner(j.overall, j.counts, lines, sites,
               title=f"Verdict ({sum(j.counts.values())} checks: {j.counts['pass']} passed, {j.counts['warn']} warned, "
                     f"{j.counts['fail']} failed, {j.counts['skip']} skipped)")


def grading_rows(metrics: dict[str, Any]) -> list[list[Any]]:
    """Per trajectory and grading: found of true, clear hazards found, at-threshold found, the missed ids."""
    rows = []
    for name, h in metrics.get("hazards", {}).items():
        g = h.get("gradings") if isinstance(h, dict) else None
        if not isinstance(g, dict):
            continue
        for key, label in (("pre_dilation", "pre-dilation bins"), ("safe_map", "safe map (paper)"),
                           ("footprint", "lander footprint")):
            e = g.get(key)
            if isinstance(e, dict):
                rows.append([name, label, f"{e['n_detected']} of {e['n_true']}",
                             f"{e['n_clear_detected']} of {e['n_clear']}",
                             f"{e['n_at_threshold_detected']} of {e['n_at_threshold']}",
                             ", ".join(e["missed_ids"]) or "none"])
    return rows


def map_extent(z: dict[str, Any]) -> tuple[float, float, float, float]:
    """(u0, u1, v0, v1), metres: the outer edges of a maps_<name>.npz's bins."""
    u, v = z["u_centres_m"], z["v_centres_m"]
    b = float(z["bin_m"])
    return (u[0] - b / 2, u[-1] + b / 2, v[0] - b / 2, v[-1] + b / 2)


def maps_series_args(maps_of: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The hazard-maps figures (Fig. 13), one per trajectory of `maps_of` ({name: its
    products/maps_<name>.npz}), as HtmlReport.figure_series / FigureSeriesJob arguments: they need
    nothing of the grading, so the validate stage can have them drawn while it grades."""
    series = tuple(({"elevation": z["height_m"], "slope_deg": z["slope_deg"], "roughness": z["roughness_m"],
                     "safety": z["safety"]}, map_extent(z), f"{name}: elevation, slope, roughness, safe map",
                    {"slope_deg": 15.0, "roughness": 0.5}) for name, z in maps_of.items())
    return {"fn": maps_figures, "args": (series,), "captions": tuple(f"Hazard maps, {n}" for n in maps_of),
            "names": tuple(f"fig13_maps_{n}" for n in maps_of), "weight": 3.0 * len(maps_of)}


def maps_series_job(maps_of: dict[str, dict[str, Any]]) -> FigureSeriesJob:
    """maps_series_args as a job (what the validate stage submits before grading)."""
    return FigureSeriesJob(**maps_series_args(maps_of))


def build_report(val: Validation, manifest: dict[str, Any], pool: FigurePool | None = None) -> HtmlReport:
    """The report of `val`; `pool`: forked workers that draw each figure as soon as it is queued (the
    figures already submitted to it, e.g. `maps_job`'s, are not drawn again); else they are drawn
    together at the end (validation.html.render_pngs)."""
    m = val.metrics
    cfg = manifest.get("config", {})
    j = judgement_of(m, cfg)
    rep = HtmlReport(f"hdtsim run report: {cfg.get('name', '?')}",
                     f"seed {manifest.get('seed')}, stages {', '.join(dict.fromkeys(manifest.get('stages', [])))}; "
                     f"versions {', '.join(f'{k} {v}' for k, v in manifest.get('versions', {}).items() if k in ('hdtsim', 'mitsuba', 'cadquery'))}",
                     pool=pool)
    add_banner(rep, j)
    rep.paragraph("A simulated rerun of the JPL hazard-detection sled test (Johnson & Skulsky, AAS 02-024). "
                  "Every product of the detection chain, computed only from what the instruments recorded, is "
                  "graded here against the simulator's exact truth.")
    head = ["quantity", "paper (HDT1B)", "this run", "mark", "reason"]
    rep.heading("Results beside the paper")
    rep.table(head, verdict_rows(j, "paper"))
    rep.paragraph("Marks: pass within the pass band, warn within the wider warn band, fail beyond it, skip when the "
                  "run has no value (the reason says why). Bands: docs/metrics.md, \"Verdicts\"; this run's: "
                  + ", ".join(f"{k} {v}" for k, v in j.spec.items()) + ".", "note")
    tol = verdict_rows(j, "tolerance")
    if tol:
        rep.heading("Configured tolerances")
        rep.table(["check", "", "this run", "mark", "reason"], tol)
    for note in m.get("notes", []):
        rep.paragraph(note, "note")
    truth = val.plots.get("truth")
    wire = target_wireframe_mrf(truth) if truth is not None else None

    # trajectories
    rep.heading("Same-trajectory test (Fig. 9)")
    rows = []
    for name, t in m["trajectory"].items():
        if "skipped" in t:
            rows.append([name, t["skipped"], "", "", ""])
        else:
            rows.append([name, t["pos_rms_m"], t["pos_max_m"], t["att_rms_mrad"], t["att_max_mrad"]])
    rep.table(["trajectory", "position RMS (m)", "position max (m)", "attitude RMS (mrad)", "attitude max (mrad)"], rows)
    rep.paragraph("truth_truth is the truth system (LDM position + digicam attitude): its error against exact truth "
                  "is what the physical test could never measure.", "note")
    if val.plots["trajectories"]:
        rep.figure_job(trajectories_figure, (val.plots["trajectories"],),
                       "Position and attitude of the bench, every trajectory", name="fig09_trajectories", weight=1.5)
    if val.plots["trajectories"]:
        rep.interactive(trajectories_3d_figure(val.plots["trajectories"]),
                        "The bench trajectories in the MRF, each axis stretched to its span (hover: test time)", name="trajectories_3d")
    if val.plots["errors"]:
        rep.figure_job(trajectory_errors_figure, (val.plots["errors"],), "Errors against the exact trajectory",
                       name="fig09_errors", weight=1.5)

    # point clouds
    pts = val.plots["points"]
    if "lidar_frame" in pts:
        rep.heading("Motion correction (Fig. 10/11)")
        pl = pts["lidar_frame"]
        panels = [("raw samples, LIDAR frame (top view)", np.column_stack([pl[:, 0], pl[:, 2]]), "x_L (m)|z_L (m)")]
        best = next((n for n in ("truth_truth", "flight_truth", "exact") if n in pts), None)
        if best:
            p = pts[best]
            panels.append((f"motion corrected ({best}), front view of the wall", p[:, :2], "u along the wall (m)|v up (m)"))
        rep.figure_job(point_cloud_figure, (panels,),
                       "Raw samples in the LIDAR frame and motion-corrected samples on the wall", name="fig10_points")
        side = [(f"{n}: side view (height w above the face)", pts[n][:, [0, 2]], "u along the wall (m)|w (m)")
                for n in ("truth_truth", "flight_truth", "exact") if n in pts]
        if side:
            rep.figure_job(point_cloud_figure, (side,), "Side views of the motion-corrected samples "
                           "(Fig. 11): the hemispheres stand out of the face", name="fig11_side", equal_aspect=False)

    # residuals
    if val.plots["residuals"]:
        rep.heading("Same-shape test (Fig. 12)")
        rows = []
        for name, s in m["shape"].items():
            if "skipped" in s:
                rows.append([name, s["skipped"], "", "", "", "", ""])
            else:
                rows.append([name, s["all"]["mean_m"], s["all"]["std_m"], s["all"]["n"],
                             s["near_hazard"]["mean_m"], s["near_hazard"]["std_m"], s["near_hazard"]["n"]])
        rep.table(["trajectory", "all: mean (m)", "all: std (m)", "all: n", "near hazard: mean (m)",
                   "near hazard: std (m)", "near hazard: n"], rows)
        rep.figure_job(residual_histograms_figure, (val.plots["residuals"],), "Residual histograms",
                       name="fig12_residuals", weight=2.0)

    # hazards
    if val.plots["maps"]:
        rep.heading("Hazard detection (Fig. 13) and same-hazards test (Fig. 14)")
        rows = []
        for name, h in m["hazards"].items():
            if not isinstance(h, dict):
                continue
            if "skipped" in h:
                rows.append([name, h["skipped"], "", "", ""])
            else:
                rows.append([name, h["n_true"], h["n_detected"], ", ".join(h["missed_ids"]) or "none",
                             h["false_alarm_area_m2"]])
        rep.table(["trajectory", "true hazards", "detected", "missed", "false-alarm area (m²)"], rows)
        rows = grading_rows(m)
        if rows:
            rep.paragraph("The three gradings (docs/metrics.md): a hazard is found on the pre-dilation bins (an "
                          "exceeding bin inside its disc), on the safe map (no safe bin in its footprint: the "
                          "paper's grading, Fig. 14) or by the lander footprint (an exceeding bin whose lander disc "
                          "holds its apex). 'At threshold': |true height - threshold| within the band of the "
                          "measurement error.")
            rep.table(["trajectory", "grading", "found", "clear hazards found", "at threshold found", "missed"], rows)
        site_marks = {v.id: v for v in j.by_section("site")}
        rows = []
        for name, s in m["site"].items():
            v = site_marks.get(f"site.{name}")
            if "skipped" in s:
                continue
            status = s.get("status", "found")
            rows.append([name, status if status == "found" else f"{status}: {s.get('reason', '')}",
                         s.get("u_m", float("nan")), s.get("v_m", float("nan")),
                         "–" if s.get("truly_safe") is None else s["truly_safe"], s.get("max_height_m", float("nan")),
                         Mark(v.status) if v else "", Reason(v.reason) if v else Reason("")])
        if rows:
            rep.table(["trajectory", "site status", "site u (m)", "site v (m)", "truly safe",
                       "max height in footprint (m)", "mark", "reason"], rows)
        series = rep.figure_series(**maps_series_args({n: e["maps"] for n, e in val.plots["maps"].items()}))
        for k, (name, entry) in enumerate(val.plots["maps"].items()):
            z = entry["maps"]
            extent = map_extent(z)
            rep.figure_slot(series, k)
            from_frame = lambda p: np.column_stack([(p - z["frame_origin_m"]) @ z["frame_e_u"],  # noqa: E731
                                                    (p - z["frame_origin_m"]) @ z["frame_e_v"]])
            hz = entry.get("hemispheres_mrf")
            site = m["site"].get(name, {})
            site_uv = np.array([site["u_m"], site["v_m"]]) if site.get("u_m") is not None and "skipped" not in site else None
            if hz is not None:
                rep.figure_job(safe_map_with_hazards_figure,
                               (z["safety"], extent, from_frame(hz["centres"]), hz["radii"], entry["detected"], site_uv,
                                float(z["lander_diameter_m"]), f"{name}: safe map with the true hazards (dashed: missed)"),
                               f"Safe map and true hazards, {name}", name=f"fig14_safe_{name}")
            pts_mrf = None
            if truth is not None and name in val.plots["points"]:
                w = val.plots["points"][name]
                pts_mrf = w @ truth.R_mrf_wall.T + truth.t_mrf_wall_m
            rep.interactive(safe_map_3d_figure(z, pts_mrf, wire, site_uv, f"{name}: safe map draped on the elevation, "
                                               "CAD wireframe, motion-corrected samples (Fig. 14)"),
                            f"Fig. 14 in 3-D, {name}: safe (green), unsafe (red), unknown (yellow) on the elevation map, "
                            "with the analytic target's wireframe, the motion-corrected samples and the selected site",
                            name=f"fig14_3d_{name}")

    rep.heading("Timings")
    rep.table(["stage", "seconds"], [[k, v] for k, v in manifest.get("timings_s", {}).items()])
    rep.render_figures()  # all at once: in parallel where the machine allows (validation.html)
    return rep
