"""The paper's figures, from arrays (matplotlib, Agg). Each function returns a Figure.

Every figure has a fixed layout (`fixed_layout`: margins and gaps in inches, set before anything is
drawn) instead of `tight_layout` and `savefig(bbox_inches="tight")`: each of those lays out or draws
the whole figure once more (all its text and ticks), which was most of a figure's cost (issue 16,
docs/metrics.md "Speed"). Histograms are one filled step patch per axes (`stairs`), not one bar
patch per bin."""
from __future__ import annotations

from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap, to_hex  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

COLORS = {"exact": "k", "truth_truth": "tab:blue", "flight": "tab:red", "flight_truth": "tab:green",
          "lidar_aided": "tab:purple"}


def _c(name: str) -> str:
    return COLORS.get(name, None) or "tab:gray"


# Titles at a fixed height just above the axes: matplotlib's automatic title position (titley None)
# measures the axes' top tick labels at every draw to lift the title over them, and none of these
# figures has top tick labels (a fifth of a histogram panel's drawing time).
_TITLE_Y = 1.0


def fixed_layout(fig, left_in: float = 0.8, right_in: float = 0.2, bottom_in: float = 0.55, top_in: float = 0.5,
                 wspace_in: float = 0.0, hspace_in: float = 0.0):
    """Place the figure's subplot grid with margins and gaps given in inches (matplotlib's wspace and
    hspace are fractions of the mean axes width and height), and mark the figure so that
    validation.html.figure_png saves it as laid out (no second, tight-bbox draw)."""
    w, h = fig.get_size_inches()
    gs = fig.axes[0].get_subplotspec().get_gridspec() if fig.axes else None
    nrows, ncols = gs.get_geometry() if gs is not None else (1, 1)
    aw = (w - left_in - right_in - (ncols - 1) * wspace_in) / ncols
    ah = (h - bottom_in - top_in - (nrows - 1) * hspace_in) / nrows
    fig.subplots_adjust(left=left_in / w, right=1 - right_in / w, bottom=bottom_in / h, top=1 - top_in / h,
                        wspace=wspace_in / aw if ncols > 1 else None, hspace=hspace_in / ah if nrows > 1 else None)
    fig.hdt_fixed_layout = True  # read by validation.html.figure_png
    return fig


def trajectories_figure(series: Mapping[str, dict], title: str = "Trajectories (Fig. 9)"):
    """series[name] = {"t_s", "position_m" (N,3), "euler_deg" (N,3) (yaw, pitch, roll)}."""
    fig, axes = plt.subplots(2, 3, figsize=(12, 5.5), sharex=True)
    fixed_layout(fig, left_in=0.75, right_in=0.15, bottom_in=0.5, top_in=0.4, wspace_in=0.85, hspace_in=0.15)
    labels_p = ["x (m)", "y (m)", "z (m)"]
    labels_a = ["yaw (deg)", "pitch (deg)", "roll (deg)"]
    for name, s in series.items():
        lw = 2.2 if name == "exact" else 1.0
        for k in range(3):
            axes[0, k].plot(s["t_s"], s["position_m"][:, k], color=_c(name), lw=lw, label=name)
            axes[1, k].plot(s["t_s"], s["euler_deg"][:, k], color=_c(name), lw=lw, label=name)
    for k in range(3):
        axes[0, k].set_ylabel(labels_p[k])
        axes[1, k].set_ylabel(labels_a[k])
        axes[1, k].set_xlabel("t (s)")
        axes[0, k].grid(alpha=0.3)
        axes[1, k].grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    return fig


def trajectory_errors_figure(errors: Mapping[str, dict], title: str = "Trajectory errors against exact truth"):
    """errors[name] = {"t_s", "position_error_m" (N,), "attitude_error_mrad" (N,)}."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.6))
    fixed_layout(fig, left_in=0.8, right_in=0.15, bottom_in=0.5, top_in=0.4, wspace_in=0.9)
    for name, e in errors.items():
        axes[0].semilogy(e["t_s"], np.maximum(e["position_error_m"], 1e-6), color=_c(name), lw=1, label=name)
        axes[1].semilogy(e["t_s"], np.maximum(e["attitude_error_mrad"], 1e-6), color=_c(name), lw=1, label=name)
    axes[0].set_ylabel("|position error| (m)")
    axes[1].set_ylabel("attitude error (mrad)")
    for a in axes:
        a.set_xlabel("t (s)")
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.suptitle(title)
    return fig


def point_cloud_figure(panels: Sequence[tuple[str, np.ndarray, str]], outline: np.ndarray | None = None,
                       max_points: int = 60000, seed: int = 0, equal_aspect: bool = True):
    """panels: (title, points (N, 2) already in the plotting plane, axis labels "x|y"); an optional
    outline (M, 2) polyline (the target) drawn over each panel."""
    rows = len(panels) if not equal_aspect else 1
    cols = 1 if not equal_aspect else len(panels)
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols if equal_aspect else 12, 4.5 if equal_aspect else 2.6 * rows),
                             squeeze=False)
    if equal_aspect:
        fixed_layout(fig, left_in=0.7, right_in=0.15, bottom_in=0.5, top_in=0.35, wspace_in=0.85)
    else:
        fixed_layout(fig, left_in=0.7, right_in=0.15, bottom_in=0.5, top_in=0.3, hspace_in=0.75)
    axes = axes.reshape(1, -1)
    rng = np.random.default_rng(seed)
    for ax, (title, pts, labels) in zip(axes[0], panels):
        pts = np.asarray(pts)
        if len(pts) > max_points:
            pts = pts[rng.choice(len(pts), max_points, replace=False)]
        ax.scatter(pts[:, 0], pts[:, 1], s=0.3, c="tab:blue", alpha=0.5, linewidths=0)
        if outline is not None:
            ax.plot(outline[:, 0], outline[:, 1], "k-", lw=0.8)
        xl, yl = labels.split("|")
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_title(title, y=_TITLE_Y)
        if equal_aspect:
            ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    return fig


def residual_histograms_figure(residuals: Mapping[str, tuple[np.ndarray, np.ndarray]], clip_m: float = 0.5):
    """residuals[name] = (r (N,), near_hazard mask (N,)): top row all samples, bottom near hazards."""
    names = list(residuals)
    fig, axes = plt.subplots(2, len(names), figsize=(4.2 * len(names), 6), squeeze=False)
    fixed_layout(fig, left_in=0.6, right_in=0.15, bottom_in=0.5, top_in=0.85, wspace_in=0.65, hspace_in=0.85)
    bins = np.linspace(-clip_m, clip_m, 81)
    for j, name in enumerate(names):
        r, near = residuals[name]
        for i, (sel, lab) in enumerate(((np.ones(len(r), bool), "all samples"), (near, "closer to a hemisphere"))):
            x = r[sel]
            ax = axes[i, j]
            counts, _ = np.histogram(np.clip(x, -clip_m, clip_m), bins=bins)
            ax.stairs(counts, bins, fill=True, color=_c(name), alpha=0.8)  # one patch, not one per bin
            if len(x):
                ax.set_title(f"{name}: {lab}\nmean {np.mean(x) * 100:.1f} cm, std {np.std(x) * 100:.1f} cm, n={len(x)}",
                             fontsize=9, y=_TITLE_Y)
            else:
                ax.set_title(f"{name}: {lab}\n(no samples)", fontsize=9, y=_TITLE_Y)
            ax.set_xlabel("residual r (m)")
            ax.grid(alpha=0.3)
    fig.suptitle("Residuals of motion-corrected samples against the analytic target (Fig. 12)")
    return fig


_CBAR = {"fraction": 0.08, "pad": 0.02, "aspect": 12}  # the maps' colour bars: slim, their labels in the slot


def _image_height_in(width_in: float, extent: tuple[float, float, float, float], min_in: float = 0.8,
                     max_in: float = 4.0) -> float:
    """The height (inches) of an equal-aspect image of `extent` drawn `width_in` wide, within bounds."""
    du, dv = abs(extent[1] - extent[0]), abs(extent[3] - extent[2])
    return float(np.clip(width_in * dv / du, min_in, max_in)) if du > 0 and dv > 0 else 2.0


def maps_figure(maps: Mapping[str, np.ndarray], extent: tuple[float, float, float, float], title: str,
                thresholds: Mapping[str, float] | None = None):
    """maps: {"elevation": m, "slope_deg": deg, "roughness": m, "safety": 0 safe/1 unsafe/2 unknown}."""
    keys = [k for k in ("elevation", "slope_deg", "roughness", "safety") if k in maps]
    # each panel as tall as the map's aspect makes it at the figure's width (no blank band to crop)
    left, right, top, bottom, gap = 0.85, 0.25, 0.7, 0.5, 0.6
    img_h = _image_height_in((12 - left - right) * (1 - _CBAR["fraction"] - _CBAR["pad"]), extent)
    fig, axes = plt.subplots(len(keys), 1, figsize=(12, top + bottom + len(keys) * img_h + (len(keys) - 1) * gap),
                             squeeze=False)
    fixed_layout(fig, left_in=left, right_in=right, bottom_in=bottom, top_in=top, hspace_in=gap)
    thresholds = thresholds or {}
    for ax, k in zip(axes[:, 0], keys):
        m = np.asarray(maps[k], float)
        if k == "safety":
            cmap = ListedColormap(["#2ca02c", "#d62728", "#ffdd33"])
            im = ax.imshow(m, origin="lower", extent=extent, cmap=cmap, vmin=-0.5, vmax=2.5, interpolation="nearest")
            cb = fig.colorbar(im, ax=ax, ticks=[0, 1, 2], **_CBAR)
            cb.ax.set_yticklabels(["safe", "unsafe", "unknown"])
        elif k == "elevation":
            im = ax.imshow(m, origin="lower", extent=extent, cmap="jet", interpolation="nearest")
            fig.colorbar(im, ax=ax, label="height (m)", **_CBAR)
        else:
            vmax = thresholds.get(k)
            im = ax.imshow(m, origin="lower", extent=extent, cmap="RdYlGn_r", vmin=0, vmax=vmax, interpolation="nearest")
            fig.colorbar(im, ax=ax, label=k, **_CBAR)
        ax.set_title(k, y=_TITLE_Y)
        ax.set_ylabel("v (m)")
    axes[-1, 0].set_xlabel("u along the target (m)")
    fig.suptitle(title)
    return fig


_MAP_KEYS = ("elevation", "slope_deg", "roughness", "safety")


def maps_figures(series: Sequence[tuple]):
    """maps_figure(*args) for each args of `series`, one after the other (a generator: draw or save each
    figure before asking for the next). Where an entry has the layout of the one before (the same map
    keys, extent and thresholds: a run's trajectories share the map grid), the same figure is redrawn
    with the new maps and title instead of building a new one: the axes, colour bars and their ticks
    are made once (0.4 s less CPU for hdt1b's four, issue 16), and the pixels are those of a new
    figure (tests/test_validation_figures.py)."""
    fig, prev = None, None
    for args in series:
        maps, extent, title = args[0], args[1], args[2]
        thresholds = dict(args[3]) if len(args) > 3 and args[3] else {}
        keys = tuple(k for k in _MAP_KEYS if k in maps)
        key = (keys, tuple(float(x) for x in extent), tuple(sorted(thresholds.items())))
        # reused only where the one autoscaled colour range is the elevation's and it has finite values
        reusable = (all(thresholds.get(k) is not None for k in ("slope_deg", "roughness") if k in keys)
                    and ("elevation" not in keys or np.isfinite(np.asarray(maps["elevation"], float)).any()))
        if fig is not None and key == prev and reusable:
            images = [ax.images[0] for ax in fig.axes if ax.images]
            for im, k in zip(images, keys):
                im.set_data(np.asarray(maps[k], float))
                if k == "elevation":  # as a new imshow does: the colour range from the data
                    im.norm.vmin = None
                    im.norm.vmax = None
                    im.autoscale_None()
            fig._suptitle.set_text(title)
        else:
            fig = maps_figure(*args)
            prev = key if reusable else None
        yield fig


def safe_map_with_hazards_figure(safety: np.ndarray, extent: tuple[float, float, float, float],
                                 hemispheres_uv: np.ndarray, radii_m: np.ndarray, detected: np.ndarray | None,
                                 site_uv: np.ndarray | None, lander_diameter_m: float, title: str):
    """The safe map with the true hemispheres outlined (Fig. 14); missed hazards dashed."""
    left, right, top, bottom = 0.85, 0.15, 0.35, 0.5
    fig, ax = plt.subplots(figsize=(12, top + bottom + _image_height_in(12 - left - right, extent, max_in=6.0)))
    fixed_layout(fig, left_in=left, right_in=right, bottom_in=bottom, top_in=top)
    cmap = ListedColormap(["#2ca02c", "#d62728", "#ffdd33"])
    ax.imshow(safety, origin="lower", extent=extent, cmap=cmap, vmin=-0.5, vmax=2.5, interpolation="nearest", alpha=0.85)
    for k, (c, r) in enumerate(zip(hemispheres_uv, radii_m)):
        missed = detected is not None and k < len(detected) and not detected[k]
        ax.add_patch(Circle(c, r, fill=False, ec="k", lw=1.2, ls="--" if missed else "-"))
    if site_uv is not None:
        ax.add_patch(Circle(site_uv, lander_diameter_m / 2, fill=False, ec="b", lw=2))
        ax.plot(*site_uv, "b+", ms=12)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("u along the target (m)")
    ax.set_ylabel("v (m)")
    ax.set_title(title, y=_TITLE_Y)
    return fig


# ---------------------------------------------------------------------------------------------- 3-D (plotly)
# Interactive views: each function returns a plotly figure as a plain dict ({"data": [...], "layout": {...}})
# that validation.html embeds (plotly.js inlined once per report, docs/metrics.md "The report"). Arrays are
# decimated (seeded, so the report is reproducible) and rounded to the millimetre to keep the file small.
SAFETY_COLORSCALE = [[0.0, "#2ca02c"], [1 / 3, "#2ca02c"], [1 / 3, "#d62728"], [2 / 3, "#d62728"],
                     [2 / 3, "#ffdd33"], [1.0, "#ffdd33"]]


def _list(a: np.ndarray, decimals: int = 3) -> list:
    """Rounded values as a JSON list, NaN as None (plotly leaves a gap)."""
    a = np.round(np.asarray(a, float), decimals)
    out = a.tolist()
    if np.isnan(a).any():
        if a.ndim == 1:
            out = [None if x != x else x for x in out]
        else:
            out = [[None if x != x else x for x in row] for row in out]
    return out


def decimate(n: int, max_n: int, seed: int = 0) -> np.ndarray:
    """Indices of at most max_n of n items, sorted (a seeded random subset when n > max_n)."""
    if n <= max_n:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, max_n, replace=False))


def _polylines(lines: Sequence[np.ndarray]) -> np.ndarray:
    """(K_i, 3) polylines joined into one (sum K_i + len - 1, 3) array with NaN rows between them."""
    out = []
    for ln in lines:
        if out:
            out.append(np.full((1, 3), np.nan))
        out.append(np.asarray(ln, float))
    return np.concatenate(out) if out else np.zeros((0, 3))


def target_wireframe_mrf(truth, n_arc: int = 24) -> np.ndarray:
    """The analytic target as polylines in the MRF (NaN-separated): the wall outline, each board's
    front face, and each hemisphere's base circle and two meridians (the CAD wireframe of Fig. 14)."""
    L, H = truth.wall_length_m, truth.wall_height_m
    wall = np.array([[0, 0, 0], [L, 0, 0], [L, H, 0], [0, H, 0], [0, 0, 0]], float) @ truth.R_mrf_wall.T + truth.t_mrf_wall_m
    lines = [wall]
    for c in truth.board_corners_mrf_m:
        lines.append(np.vstack([c, c[:1]]))
    ang = np.linspace(0, 2 * np.pi, n_arc + 1)
    half = np.linspace(0, np.pi, n_arc // 2 + 1)
    for c, n, r in zip(truth.hemi_center_mrf_m, truth.hemi_normal_mrf, truth.hemi_radius_m):
        n = n / np.linalg.norm(n)
        a = np.cross(n, [0.0, 1.0, 0.0] if abs(n[1]) < 0.9 else [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        lines.append(c + r * (np.cos(ang)[:, None] * a + np.sin(ang)[:, None] * b))
        for e in (a, b):
            lines.append(c + r * (np.cos(half)[:, None] * e + np.sin(half)[:, None] * n))
    return _polylines(lines)


def to_map_frame(p_mrf: np.ndarray, maps: Mapping[str, np.ndarray]) -> np.ndarray:
    """MRF points in the map frame of a maps_<name>.npz: (u, v, h along the map normal), metres."""
    d = np.asarray(p_mrf, float) - maps["frame_origin_m"]
    return np.column_stack([d @ maps["frame_e_u"], d @ maps["frame_e_v"], d @ maps["frame_normal"]])


def safe_map_3d_figure(maps: Mapping[str, np.ndarray], points_mrf: np.ndarray | None, wireframe_mrf: np.ndarray | None,
                       site_uv: np.ndarray | None, title: str, max_points: int = 15000, max_cells: int = 60000,
                       seed: int = 0) -> dict:
    """Fig. 14 in 3-D: the safe map (green safe, red unsafe, yellow unknown) draped on the elevation
    map, the motion-corrected samples (decimated) and the CAD wireframe, in the map frame (u along the
    target, v up it, h out of it toward the sled), h exaggerated in the view."""
    h = np.asarray(maps["height_m"], float)
    step = max(1, int(np.ceil(np.sqrt(h.size / max_cells))))
    u = np.asarray(maps["u_centres_m"], float)[::step]
    v = np.asarray(maps["v_centres_m"], float)[::step]
    hs = h[::step, ::step]
    safety = np.asarray(maps["safety"], float)[::step, ::step]
    data = [{"type": "surface", "name": "safe map on elevation", "x": _list(u), "y": _list(v), "z": _list(hs),
             "surfacecolor": _list(safety, 0), "cmin": -0.5, "cmax": 2.5, "colorscale": SAFETY_COLORSCALE,
             "colorbar": {"tickvals": [0, 1, 2], "ticktext": ["safe", "unsafe", "unknown"], "len": 0.6},
             "hovertemplate": "u %{x:.2f} m<br>v %{y:.2f} m<br>h %{z:.3f} m<extra>elevation</extra>"}]
    if wireframe_mrf is not None and len(wireframe_mrf):
        w = to_map_frame(wireframe_mrf, maps)
        data.append({"type": "scatter3d", "mode": "lines", "name": "CAD wireframe (analytic target)",
                     "x": _list(w[:, 0]), "y": _list(w[:, 1]), "z": _list(w[:, 2]),
                     "line": {"color": "#222222", "width": 2}, "hoverinfo": "skip"})
    if points_mrf is not None and len(points_mrf):
        p = np.asarray(points_mrf, float)
        p = p[np.all(np.isfinite(p), axis=1)]
        p = to_map_frame(p[decimate(len(p), max_points, seed)], maps)
        data.append({"type": "scatter3d", "mode": "markers", "name": f"motion-corrected samples ({len(p)} shown)",
                     "x": _list(p[:, 0]), "y": _list(p[:, 1]), "z": _list(p[:, 2]),
                     "marker": {"size": 1.5, "color": "#1f3f7f", "opacity": 0.5},
                     "visible": "legendonly"})
    if site_uv is not None:
        r = float(maps["lander_diameter_m"]) / 2
        a = np.linspace(0, 2 * np.pi, 49)
        data.append({"type": "scatter3d", "mode": "lines", "name": "selected site (lander footprint)",
                     "x": _list(site_uv[0] + r * np.cos(a)), "y": _list(site_uv[1] + r * np.sin(a)),
                     "z": [0.05] * len(a), "line": {"color": "#0033ff", "width": 6}})
    du = float(np.ptp(u)) if len(u) > 1 else 1.0
    dv = float(np.ptp(v)) if len(v) > 1 else 1.0
    layout = {"title": {"text": title}, "height": 560, "margin": {"l": 0, "r": 0, "t": 40, "b": 0},
              "legend": {"x": 0, "y": 1},
              "scene": {"xaxis": {"title": {"text": "u along the target (m)"}},
                        "yaxis": {"title": {"text": "v (m)"}}, "zaxis": {"title": {"text": "h (m)"}},
                        "aspectmode": "manual",
                        "aspectratio": {"x": 2.0, "y": max(0.2, 2.0 * dv / du), "z": 0.25},
                        "camera": {"eye": {"x": 0.2, "y": -1.5, "z": 1.5}}}}
    return {"data": data, "layout": layout}


def trajectories_3d_figure(series: Mapping[str, dict], max_points: int = 3000,
                           title: str = "Bench trajectories in the MRF") -> dict:
    """The trajectories (series[name] = {"t_s", "position_m" (N, 3)}) as 3-D lines in the MRF, each
    axis stretched to its own span (the cross-track drift of an estimate is centimetres to metres over
    a kilometre of track); hover gives the test time."""
    data = []
    for name, s in series.items():
        p = np.asarray(s["position_m"], float)
        t = np.asarray(s["t_s"], float)
        idx = np.unique(np.linspace(0, len(p) - 1, min(len(p), max_points)).astype(int)) if len(p) else np.arange(0)
        data.append({"type": "scatter3d", "mode": "lines", "name": name, "x": _list(p[idx, 0]),
                     "y": _list(p[idx, 1]), "z": _list(p[idx, 2]), "text": _list(t[idx], 2),
                     "line": {"color": to_hex(_c(name)), "width": 5 if name == "exact" else 3},
                     "hovertemplate": f"{name}<br>t %{{text}} s<br>x %{{x:.3f}} m<br>y %{{y:.3f}} m<br>z %{{z:.2f}} m"
                                      "<extra></extra>"})
    layout = {"title": {"text": title}, "height": 520, "margin": {"l": 0, "r": 0, "t": 40, "b": 0},
              "scene": {"xaxis": {"title": {"text": "x (m)"}}, "yaxis": {"title": {"text": "y up (m)"}},
                        "zaxis": {"title": {"text": "z along the track (m)"}}, "aspectmode": "cube"}}
    return {"data": data, "layout": layout}
