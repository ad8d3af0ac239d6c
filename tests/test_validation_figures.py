"""The report's matplotlib figures (validation/figures.py) on constructed data: their fixed layouts
keep every label inside the canvas and apart from the other panels' (no tight_layout, no cropping,
issue 16), they are saved at their own size, and the histogram figure draws the counts of the data."""
import io

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.image import imread  # noqa: E402

from hdtsim.validation import figures as F  # noqa: E402
from hdtsim.validation.html import figure_png  # noqa: E402

NAMES = ("exact", "truth_truth", "flight", "flight_truth", "lidar_aided")


def _series(n: int = 2000) -> dict:
    t = np.linspace(-2, 24, n)
    out = {}
    for k, name in enumerate(NAMES):
        p = np.column_stack([-0.02 * k * t**2 / 24, 1.45 - 0.03 * k * t, 960 / (1 + np.exp(-(t - 10) / 3))])
        e = np.column_stack([0.05 * np.sin(3 * t + k), 0.1 * np.cos(2 * t), 0.07 * np.sin(5 * t)])
        out[name] = {"t_s": t, "position_m": p, "euler_deg": e}
    return out


def _maps(nu: int = 265, nv: int = 41, bin_m: float = 0.25):
    u = (np.arange(nu) - nu / 2) * bin_m
    v = (np.arange(nv) - nv / 2) * bin_m
    U, V = np.meshgrid(u, v)
    h = 0.6 * np.exp(-((U % 3 - 1.5) ** 2 + (V - 1) ** 2) / 0.3)
    maps = {"elevation": h, "slope_deg": 30 * h, "roughness": h, "safety": (h > 0.3).astype(int) + (V > 4)}
    extent = (u[0] - bin_m / 2, u[-1] + bin_m / 2, v[0] - bin_m / 2, v[-1] + bin_m / 2)
    return maps, extent


def _figures():
    rng = np.random.default_rng(0)
    series = _series()
    errors = {n: {"t_s": s["t_s"], "position_error_m": np.abs(s["position_m"][:, 0]) + 1e-3,
                  "attitude_error_mrad": np.abs(s["euler_deg"][:, 0]) * 10 + 0.01} for n, s in series.items()}
    pts = rng.uniform([0, 0, -0.1], [65, 12, 0.8], (30000, 3))
    residuals = {n: (rng.normal(0, 0.06, 20000), rng.random(20000) < 0.1) for n in NAMES}
    maps, extent = _maps()
    return {
        "trajectories": F.trajectories_figure(series),
        "errors": F.trajectory_errors_figure(errors),
        "points": F.point_cloud_figure([("raw", pts[:, [0, 2]], "x_L (m)|z_L (m)"), ("front", pts[:, :2], "u (m)|v (m)")]),
        "side": F.point_cloud_figure([(f"{n}: side", pts[:, [0, 2]], "u (m)|w (m)") for n in NAMES[:3]],
                                     equal_aspect=False),
        "residuals": F.residual_histograms_figure(residuals),
        "maps": F.maps_figure(maps, extent, "maps", {"slope_deg": 15.0, "roughness": 0.5}),
        "safe": F.safe_map_with_hazards_figure(maps["safety"], extent, np.array([[0.0, 1.0], [3.0, -2.0]]),
                                               np.array([0.7, 0.5]), np.array([True, False]), np.array([10.0, 0.0]),
                                               3.0, "safe map"),
    }


@pytest.fixture(scope="module")
def figures():
    return _figures()


def _layout_problems(fig) -> list[str]:
    """What a reader would see wrong: an axes' labels, title or tick labels off the canvas, or two
    panels' (or a panel's and the suptitle's) boxes overlapping by more than 2 px."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    out, boxes = [], []
    for ax in fig.axes:
        bb = ax.get_tightbbox(r)  # the axes with its tick labels, axis labels, title, legend
        if bb.x0 < -1 or bb.y0 < -1 or bb.x1 > W + 1 or bb.y1 > H + 1:
            out.append(f"off the canvas: {ax.get_title()!r} {bb} in {W}x{H}")
        boxes.append(bb)
    if fig._suptitle is not None:
        boxes.append(fig._suptitle.get_window_extent(r))
    for i in range(len(boxes)):
        for j in range(i):
            a, b = boxes[i], boxes[j]
            if min(a.x1, b.x1) - max(a.x0, b.x0) > 2 and min(a.y1, b.y1) - max(a.y0, b.y0) > 2:
                out.append(f"overlap: boxes {j} and {i}")
    return out


@pytest.mark.parametrize("name", ["trajectories", "errors", "points", "side", "residuals", "maps", "safe"])
def test_fixed_layout_keeps_labels_on_the_canvas_and_apart(figures, name):
    fig = figures[name]
    assert getattr(fig, "hdt_fixed_layout", False) and fig.get_layout_engine() is None
    assert _layout_problems(fig) == []


def test_layout_check_sees_a_clipped_or_crowded_layout():
    fig = F.trajectory_errors_figure({"x": {"t_s": np.arange(5.0), "position_error_m": np.ones(5),
                                            "attitude_error_mrad": np.ones(5)}})
    F.fixed_layout(fig, left_in=0.05, wspace_in=0.9)  # the y labels off the left edge
    assert any("off the canvas" in p for p in _layout_problems(fig))
    F.fixed_layout(fig, left_in=0.8, wspace_in=0.05)  # the right panel's labels over the left panel
    assert any("overlap" in p for p in _layout_problems(fig))


def test_fixed_layout_figures_are_saved_at_their_size_others_cropped():
    fig = F.safe_map_with_hazards_figure(*(lambda m, e: (m["safety"], e))(*_maps()), np.zeros((0, 2)), np.zeros(0),
                                         None, None, 3.0, "t")
    w, h = fig.get_size_inches()
    img = imread(io.BytesIO(figure_png(fig, dpi=50)))
    assert abs(img.shape[0] - h * 50) <= 1 and abs(img.shape[1] - w * 50) <= 1
    import matplotlib.pyplot as plt

    other, ax = plt.subplots(figsize=(6, 4))  # not laid out by fixed_layout: cropped to its drawn extent
    ax.plot([0, 1])
    img = imread(io.BytesIO(figure_png(other, dpi=50)))
    assert img.shape[0] < 4 * 50 and img.shape[1] < 6 * 50


def test_map_figures_are_as_tall_as_the_map():
    maps, extent = _maps(nu=265, nv=41)
    long = F.maps_figure(maps, extent, "long")
    maps2, extent2 = _maps(nu=100, nv=60)
    tall = F.maps_figure(maps2, extent2, "tall")
    # image height = width * aspect: 41/265 of the width against 60/100
    assert tall.get_size_inches()[1] > long.get_size_inches()[1] + 4
    ax = long.axes[0]
    long.canvas.draw()
    pos = ax.get_position()
    w_in, h_in = pos.width * long.get_size_inches()[0], pos.height * long.get_size_inches()[1]
    assert h_in / w_in == pytest.approx((extent[3] - extent[2]) / (extent[1] - extent[0]), rel=0.02)


def test_residual_histograms_draw_the_clipped_counts():
    rng = np.random.default_rng(1)
    r = np.concatenate([rng.normal(0.02, 0.05, 5000), [0.9, -2.0]])  # two beyond the clip: in the end bins
    near = np.zeros(len(r), bool)
    near[:700] = True
    fig = F.residual_histograms_figure({"truth_truth": (r, near)}, clip_m=0.5)
    top, bottom = fig.axes[0], fig.axes[1]
    assert len(top.patches) == 1 and len(bottom.patches) == 1  # one step patch each, not one per bin
    bins = np.linspace(-0.5, 0.5, 81)
    for ax, sel in ((top, np.ones(len(r), bool)), (bottom, near)):
        counts = np.histogram(np.clip(r[sel], -0.5, 0.5), bins=bins)[0]
        path = ax.patches[0].get_path().vertices
        top_edge = path[(path[:, 1] > 0)]
        assert top_edge[:, 1].max() == counts.max()
        assert counts.sum() == sel.sum()
        assert f"n={sel.sum()}" in ax.get_title() and f"std {np.std(r[sel]) * 100:.1f} cm" in ax.get_title()


def test_maps_figures_redrawn_give_the_pixels_of_new_figures():
    """maps_figures (issue 16) redraws one figure for entries of the same layout: each PNG must be the
    one a new maps_figure gives (bytes: same pixels, same encoder), across a changed elevation range
    (the autoscaled colour bar), a title, NaN bins, and a change of extent (a new figure)."""
    maps, extent = _maps()
    th = {"slope_deg": 15.0, "roughness": 0.5}
    m2 = {k: v * (3.0 if k != "safety" else 1) - (0.4 if k == "elevation" else 0) for k, v in maps.items()}
    m2["elevation"] = m2["elevation"].copy()
    m2["elevation"][:5, :40] = np.nan
    m3, e3 = _maps(nu=120, nv=50)
    series = [(maps, extent, "first", th), (m2, extent, "second", th), (m3, e3, "third", th), (m3, e3, "fourth", th)]
    redrawn, figs = [], []
    for fig in F.maps_figures(series):
        figs.append(fig)
        redrawn.append(figure_png(fig, close=False))
    assert figs[0] is figs[1] and figs[2] is not figs[1] and figs[3] is figs[2]  # reused where the layout is the same
    fresh = [figure_png(F.maps_figure(*args)) for args in series]
    assert redrawn[0] != redrawn[1]  # the data and title did change
    for k, (a, b) in enumerate(zip(redrawn, fresh)):
        assert a == b, f"entry {k}: a redrawn figure differs from a new one"


def test_fixed_layout_png_is_rgb_with_matplotlibs_pixels():
    """figure_png saves a fixed-layout figure as RGB (its canvas is opaque) with the pixels of
    matplotlib's own RGBA PNG of it, at the same size and dpi."""
    from PIL import Image

    maps, extent = _maps()
    ours = Image.open(io.BytesIO(figure_png(F.maps_figure(maps, extent, "m", {"slope_deg": 15.0, "roughness": 0.5}))))
    fig = F.maps_figure(maps, extent, "m", {"slope_deg": 15.0, "roughness": 0.5})
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    theirs = Image.open(io.BytesIO(buf.getvalue()))
    assert ours.mode == "RGB" and theirs.mode == "RGBA"
    assert ours.info["dpi"] == pytest.approx(theirs.info["dpi"], abs=0.01)
    a, b = np.asarray(ours.convert("RGBA")), np.asarray(theirs)
    assert a.shape == b.shape and np.array_equal(a, b)
