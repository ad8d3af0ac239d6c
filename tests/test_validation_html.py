"""The HTML report machinery: self-contained, loads in headless Chromium with every image decoded."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from chromium_page import chromium, load_page  # noqa: E402
from hdtsim.validation.html import HtmlReport  # noqa: E402


def _report():
    rep = HtmlReport("test report", "constructed")
    rep.heading("A table")
    rep.table(["name", "value"], [["a", 1.23456], ["b", float("nan")], ["c", True]])
    for k in range(2):
        fig, ax = plt.subplots(figsize=(3, 2))
        ax.plot(np.arange(10) * k)
        rep.figure(fig, f"figure {k}", name=f"f{k}")
    return rep


def test_report_is_self_contained(tmp_path):
    text = _report().render()
    assert "data:image/png;base64," in text
    assert "http://" not in text and "https://" not in text and "src=\"/" not in text


@pytest.mark.skipif(chromium() is None, reason="chromium not installed (.ci/run installs it)")
def test_report_loads_in_chromium(tmp_path):
    p = tmp_path / "r.html"
    p.write_text(_report().render())
    out = load_page(p)
    assert out["attrs"].get("data-images-total") == "2"
    assert out["attrs"].get("data-images-ok") == "2"
    assert out["attrs"].get("data-errors", "") == ""
    assert out["console_errors"] == []
    # and the check can fail: a broken image and a script error are seen
    bad = tmp_path / "bad.html"
    bad.write_text(_report().render().replace("</body>", '<img src="data:image/png;base64,AAAA">'
                                              "<script>undefinedFunction()</script></body>"))
    out = load_page(bad)
    assert out["attrs"].get("data-images-ok") == "2" and out["attrs"].get("data-images-total") == "3"
    assert "undefinedFunction" in out["attrs"].get("data-errors", "")


# ---------------------------------------------------------------------------------------------- verdicts, 3-D views
import json  # noqa: E402
import re  # noqa: E402

from hdtsim.validation.html import Mark, Reason  # noqa: E402
from hdtsim.validation.verdicts import judge  # noqa: E402


def _banner_counts(dom: str) -> dict:
    m = re.search(r'<div id="verdict-banner"[^>]*>', dom)
    assert m, "no verdict banner"
    attrs = dict(re.findall(r'data-(pass|warn|fail|skip|overall)="([^"]*)"', m.group(0)))
    shown = {k: int(n) for k, n in re.findall(r'data-count="(\w+)">(\d+) ', dom)}
    return {"attrs": attrs, "shown": shown}


def _view_report(tmp_path, figure, counts=None):
    rep = HtmlReport("views", "constructed")
    if counts is not None:
        rep.banner("fail", counts, [("fail", "a failed check: why")], [("fail", "Selected site", "NOT truly safe")])
    rep.table(["check", "mark", "reason"], [["a", Mark("pass"), Reason("0.04 m <= 0.09 m")],
                                            ["b", Mark("fail"), Reason("12 of 20")]])
    rep.interactive(figure, "a 3-D view", name="v1")
    p = tmp_path / "v.html"
    p.write_text(rep.render())
    return p


def _scatter3d(n=400):
    rng = np.random.default_rng(1)
    x, y, z = rng.random((3, n))
    return {"data": [{"type": "scatter3d", "mode": "markers", "x": x.tolist(), "y": y.tolist(), "z": z.tolist(),
                      "marker": {"size": 3, "color": z.tolist()}}], "layout": {"height": 400}}


def test_marks_use_the_stylesheet_classes():
    from hdtsim.validation.html import plotly_bundle

    rep = HtmlReport("t")
    rep.table(["q", "mark"], [["a", Mark("pass")], ["b", Mark("fail")], ["c", Mark("warn")], ["d", Mark("skip")]])
    html_text = rep.render()
    for status in ("pass", "fail", "warn", "skip"):
        extra = {"pass": " good", "fail": " bad"}.get(status, "")
        assert f'class="mark {status}{extra}" data-status="{status}"' in html_text
        assert re.search(rf"\.{status}\{{color:", html_text), f"no style for .{status}"
    assert plotly_bundle()[:2000] not in html_text  # no interactive view: no library inlined


def test_interactive_view_inlines_the_library_once(tmp_path):
    rep = HtmlReport("t")
    rep.interactive(_scatter3d(), "one", name="a")
    rep.interactive(_scatter3d(), "two", name="b")
    text = rep.render()
    from hdtsim.validation.html import plotly_bundle

    assert text.count(plotly_bundle()[:2000]) == 1  # the bundle once, however many views
    assert text.count('class="view"') == 2
    assert 'src="http' not in text and "<link" not in text  # nothing fetched: opens offline


@pytest.mark.slow  # two page loads with plotly.js: ~10-30 s on a loaded machine
@pytest.mark.skipif(chromium() is None, reason="chromium not installed (.ci/run installs it)")
def test_interactive_view_renders_in_chromium(tmp_path):
    counts = {"pass": 7, "warn": 1, "fail": 2, "skip": 3}
    out = load_page(_view_report(tmp_path, _scatter3d(), counts))
    a = out["attrs"]
    assert a.get("data-errors", "") == "" and out["console_errors"] == [], (a, out["console_errors"])
    assert a.get("data-views-done") == "1"
    assert a.get("data-views-total") == "1" and a.get("data-views-ok") == "1", a
    assert '<canvas' in out["dom"]  # plotly's WebGL canvas
    b = _banner_counts(out["dom"])
    assert {k: int(b["attrs"][k]) for k in counts} == counts and b["shown"] == counts
    # and the check can fail: a 2-D (SVG) figure has no canvas; a view that throws is an error
    svg = {"data": [{"type": "scatter", "x": [0, 1], "y": [1, 0]}], "layout": {}}
    out = load_page(_view_report(tmp_path, svg))
    assert out["attrs"].get("data-views-ok") == "0" and "no canvas" in out["attrs"].get("data-errors", "")


@pytest.mark.slow
@pytest.mark.skipif(chromium() is None, reason="chromium not installed (.ci/run installs it)")
def test_report_of_a_constructed_validation(tmp_path):
    """build_report on constructed arrays (analytic target, maps, trajectories): the banner's counts are
    the judgement's, the Fig. 14 and trajectory views render, no console error."""
    from hdtsim.campaign.scenario import load_scenario
    from hdtsim.targets.truth import build_truth
    from hdtsim.validation.figures import target_wireframe_mrf, to_map_frame
    from hdtsim.validation.report import build_report
    from hdtsim.validation.validate import PAPER, Validation

    sc = load_scenario("small")
    truth = build_truth(sc.target)
    e_u, e_v = truth.R_mrf_wall[:, 0], truth.R_mrf_wall[:, 1]
    n = np.cross(e_u, e_v)
    u = np.arange(0.25, truth.wall_length_m, 0.5)
    v = np.arange(0.25, truth.wall_height_m, 0.5)
    U, V = np.meshgrid(u, v)
    P = truth.t_mrf_wall_m + U[..., None] * e_u + V[..., None] * e_v
    h = np.zeros_like(U)
    for c, r in zip(truth.hemi_center_mrf_m, truth.hemi_radius_m):
        d2 = np.sum((P - c) ** 2, axis=-1)
        h = np.maximum(h, np.sqrt(np.clip(r * r - d2, 0, None)))
    safety = np.where(h > 0.05, 1, 0).astype(np.int8)
    safety[:, :3] = 2
    maps = {"height_m": h, "safety": safety, "slope_deg": h * 10, "roughness_m": h, "u_centres_m": u,
            "v_centres_m": v, "bin_m": np.float64(0.5), "frame_origin_m": truth.t_mrf_wall_m, "frame_e_u": e_u,
            "frame_e_v": e_v, "frame_normal": n, "lander_diameter_m": np.float64(3.0)}
    # the map frame here is the wall frame: the wireframe's board corners lie at h = 0
    wire = target_wireframe_mrf(truth)
    ok = np.all(np.isfinite(wire), axis=1)
    assert np.all(np.abs(to_map_frame(wire[ok], maps)[:, 2]) <= truth.hemi_radius_m.max() + 0.1)
    t = np.linspace(0, 10, 200)
    traj = {name: {"t_s": t, "position_m": np.column_stack([0 * t + k * 0.01, 1 + 0 * t, 50 * t]),
                   "euler_deg": np.zeros((len(t), 3))} for k, name in enumerate(("exact", "truth_truth"))}
    hz = truth.true_hazards(0.5)
    metrics = {"trajectory": {"truth_truth": {"pos_rms_m": 0.02, "pos_max_m": 0.05, "att_rms_mrad": 0.5,
                                              "att_max_mrad": 1.0}},
               "shape": {}, "lidar": {"scans_of_target": 8},
               "hazards": {"n_true": len(hz), "truth_truth": {"n_true": len(hz), "n_detected": len(hz) - 1,
                                                              "missed_ids": ["H00"], "false_alarm_area_m2": 0.0}},
               "site": {"truth_truth": {"x_m": 1.0, "u_m": 20.0, "v_m": 3.0, "truly_safe": False, "on_wall": True,
                                        "max_height_m": 0.7}}, "notes": [], "paper": PAPER}
    j = judge(metrics, sc.to_dict())
    metrics["verdicts"] = j.to_json()
    plots = {"trajectories": traj, "errors": {}, "residuals": {}, "points": {"truth_truth": np.zeros((0, 3))},
             "truth": truth, "maps": {"truth_truth": {"maps": maps, "detected": np.ones(len(hz), bool),
                                                       "hemispheres_mrf": {"centres": truth.hemi_center_mrf_m[hz],
                                                                           "radii": truth.hemi_radius_m[hz]}}}}
    rep = build_report(Validation(metrics, plots), {"config": sc.to_dict(), "seed": 0, "stages": ["run"]})
    p = tmp_path / "report.html"
    p.write_text(rep.render(), encoding="utf-8")
    out = load_page(p)
    a = out["attrs"]
    assert a.get("data-errors", "") == "" and out["console_errors"] == [], (a, out["console_errors"][:3])
    assert a.get("data-views-total") == "2" and a.get("data-views-ok") == "2", a
    b = _banner_counts(out["dom"])
    assert {k: int(b["attrs"][k]) for k in j.counts} == j.counts == b["shown"]
    assert b["attrs"]["overall"] == "fail"
    assert "NOT truly safe" in out["dom"] and "Selected site (truth_truth)" in out["dom"]
    assert json.dumps(metrics["verdicts"]["counts"]) == json.dumps(j.counts)


def test_figures_are_forked_only_where_cpus_are_idle(monkeypatch):
    """figure_workers (issue 16): one worker per idle CPU, at most one per figure and per CPU of this
    process; drawn here (1) for a single figure, on one CPU, or with fewer than two CPUs idle."""
    import os

    import hdtsim.validation.html as H

    monkeypatch.delenv(H.WORKER_THREADS_ENV, raising=False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3}, raising=False)
    monkeypatch.setattr(H, "_idle_cpus", lambda cpu_ids=None: 4.0)  # an idle 4-CPU machine
    assert H.figure_workers(13) == 4 and H.figure_workers(3) == 3 and H.figure_workers(1) == 1
    monkeypatch.setattr(H, "_idle_cpus", lambda cpu_ids=None: 2.7)  # others keep one CPU and a bit busy
    assert H.figure_workers(13) == 3
    monkeypatch.setattr(H, "_idle_cpus", lambda cpu_ids=None: 1.2)  # one CPU idle: forking would only compete
    assert H.figure_workers(13) == 1
    monkeypatch.setattr(H, "_idle_cpus", lambda cpu_ids=None: None)  # not measurable here: one per CPU
    assert H.figure_workers(13) == 4
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
    monkeypatch.setattr(H, "_idle_cpus", lambda cpu_ids=None: 8.0)
    assert H.figure_workers(13) == 1


def test_figure_workers_respect_the_worker_thread_cap(monkeypatch):
    """A campaign worker's thread share (HDTSIM_WORKER_THREADS, set by campaign.executor.limit_threads)
    bounds the forked figure workers, whatever the host's idle CPUs: 2 workers x 2 forks on 2 cores was
    the oversubscription issue 16 names."""
    import os
    import sys

    import hdtsim.validation.html as H
    from hdtsim.campaign.executor import WORKER_THREADS_ENV, limit_threads

    assert WORKER_THREADS_ENV == H.WORKER_THREADS_ENV
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)), raising=False)
    monkeypatch.setattr(H, "_idle_cpus", lambda cpu_ids=None: 8.0)  # an idle 8-CPU host
    monkeypatch.setenv(H.WORKER_THREADS_ENV, "1")
    assert H.cpu_share() == (list(range(8)), 1) and H.figure_workers(13) == 1
    monkeypatch.setenv(H.WORKER_THREADS_ENV, "3")
    assert H.figure_workers(13) == 3
    monkeypatch.setenv(H.WORKER_THREADS_ENV, "junk")  # not a count: the affinity mask alone
    assert H.figure_workers(13) == 8
    monkeypatch.delenv(H.WORKER_THREADS_ENV)
    monkeypatch.setattr("hdtsim.campaign.executor._DRJIT_THREADS", None)
    monkeypatch.setenv("NUMBA_NUM_THREADS", os.environ.get("NUMBA_NUM_THREADS", "2"))  # restored after
    if "numba" in sys.modules:  # this test process keeps its own numba threads
        monkeypatch.setattr(sys.modules["numba"], "set_num_threads", lambda n: None)
    limit_threads(2, drjit=False)  # what a campaign worker's initializer does
    assert os.environ[H.WORKER_THREADS_ENV] == "2" and H.figure_workers(13) == 2


def test_idle_cpus_are_counted_over_this_process_cpus(monkeypatch):
    """_idle_cpus counts the CPUs of the affinity mask only: a busy pair of CPUs on an otherwise idle host
    is busy (the host-wide count said 14 idle)."""
    from collections import namedtuple

    import psutil

    import hdtsim.validation.html as H

    T = namedtuple("T", "user system idle")
    calls = []

    def per_cpu(percpu=False):
        assert percpu
        calls.append(1)
        k = len(calls)  # CPUs 0 and 1 busy (user time grows), 2..15 idle
        return [T(100.0 * k, 0.0, 0.0) if i < 2 else T(0.0, 0.0, 100.0 * k) for i in range(16)]

    monkeypatch.setattr(psutil, "cpu_times", per_cpu)
    assert H._idle_cpus(0.0, cpu_ids=[0, 1]) == 0.0
    assert H._idle_cpus(0.0, cpu_ids=[2, 3, 4]) == 3.0
    assert H._idle_cpus(0.0, cpu_ids=range(16)) == 14.0


def test_idle_cpus_is_measured():
    import os

    from hdtsim.validation.html import _idle_cpus

    idle = _idle_cpus(0.2)
    assert idle is None or 0.0 <= idle <= (os.cpu_count() or 1) + 1e-6
