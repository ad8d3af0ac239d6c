"""`hdtsim campaign report DIR`: a self-contained HTML summary of a campaign's results table.

For every numeric metric that varies over the ok cases: one figure with a panel per swept parameter,
the metric against the parameter; a line per combination of the other swept parameters (pooled when
there are more than a few), every case as a dot and the mean with a +/- 1 std bar over the Monte Carlo
repetitions. Metrics that do not vary are listed in a table; failed cases with their errors.
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

from hdtsim.campaign.results import RESULTS, is_number, read_results
from hdtsim.core.rundir import write_text_atomic
from hdtsim.validation.html import HtmlReport

MAX_SERIES = 6
MAX_FIGURES = 120


def _key(v: Any) -> Any:
    return json.dumps(v, sort_keys=True) if isinstance(v, (list, dict)) else v


def _stats(vals: list[float]) -> tuple[float, float]:
    n = len(vals)
    m = sum(vals) / n
    s = math.sqrt(sum((v - m) ** 2 for v in vals) / (n - 1)) if n > 1 else 0.0
    return m, s


def _panel(ax, ok_rows: list[dict[str, Any]], metric: str, param: str, others: list[str]) -> None:
    xs_all = [r.get(param) for r in ok_rows]
    numeric_x = all(is_number(x) for x in xs_all)
    cats = sorted({str(_key(x)) for x in xs_all}) if not numeric_x else None

    def to_x(k: Any) -> float:  # k: a group key, _key(value)
        return float(k) if numeric_x else float(cats.index(str(k)))
    series: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for r in ok_rows:
        series[tuple(_key(r.get(o)) for o in others)].append(r)
    if len(series) > MAX_SERIES:
        series = {("all",): ok_rows}
        pooled = True
    else:
        pooled = False
    for skey, rows in sorted(series.items(), key=lambda kv: str(kv[0])):
        groups: dict[Any, list[float]] = defaultdict(list)
        for r in rows:
            v = r.get(metric)
            if is_number(v) or isinstance(v, bool):
                groups[_key(r.get(param))].append(float(v))
        if not groups:
            continue
        xk = sorted(groups, key=to_x)
        xv = [to_x(k) for k in xk]
        stats = [_stats(groups[k]) for k in xk]
        if pooled or not others:
            label = None
        else:
            label = ", ".join(f"{o.rsplit('.', 1)[-1]}={_short(v)}" for o, v in zip(others, skey))
        line = ax.errorbar(xv, [s[0] for s in stats], yerr=[s[1] for s in stats], marker="o", ms=4, capsize=3,
                           lw=1.2, label=label)
        color = line[0].get_color()
        for x, k in zip(xv, xk):
            ax.plot([x] * len(groups[k]), groups[k], ".", color=color, alpha=0.35, ms=5)
    ax.set_xlabel(param, fontsize=8)
    if cats is not None:
        ax.set_xticks(range(len(cats)))
        ax.set_xticklabels([c[:16] for c in cats], rotation=30, fontsize=7)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[1]:
        ax.legend(fontsize=6)


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    s = str(_key(v))
    return s if len(s) <= 20 else s[:17] + "..."


def build_report(dir: Path | str) -> HtmlReport:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dir = Path(dir)
    rows, params, metrics = read_results(dir / RESULTS)
    camp = {}
    if (dir / "campaign.json").exists():
        camp = json.loads((dir / "campaign.json").read_text()).get("campaign", {})
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] == "failed"]
    pending = [r for r in rows if r["status"] not in ("ok", "failed")]
    rep = HtmlReport(f"Campaign {camp.get('name', dir.name)}",
                     f"{camp.get('description', '')} — {len(rows)} cases: {len(ok)} ok, {len(failed)} failed, "
                     f"{len(pending)} pending. Directory {dir}.")
    rep.heading("Campaign")
    reps = sorted({r.get("rep") for r in rows})
    rep.table(["item", "value"], [
        ["base scenario", camp.get("base", "?")], ["campaign seed", camp.get("seed", "?")],
        ["repetitions", len(reps)], ["stages", ", ".join(camp["stages"]) if camp.get("stages") else "all"],
        ["keep", camp.get("keep", "?")], ["cases", len(rows)], ["ok", len(ok)], ["failed", len(failed)],
        ["pending", len(pending)],
    ])
    if params:
        rep.table(["swept parameter", "values"],
                  [[p, ", ".join(_short(v) for v in sorted({_key(r.get(p)) for r in rows}, key=str))] for p in params])
    if failed:
        rep.heading("Failed cases")
        rep.table(["case", "id", "parameters", "seed", "error"],
                  [[r["index"], r["case_id"], ", ".join(f"{p}={_short(r.get(p))}" for p in params), r["seed"],
                    (r.get("error") or "").splitlines()[0][:200] if r.get("error") else ""] for r in failed],
                  left_cols=5)
    numeric = [m for m in metrics if any(is_number(r.get(m)) or isinstance(r.get(m), bool) for r in ok)]
    varying, constant = [], []
    for m in numeric:
        vals = {float(r[m]) for r in ok if is_number(r.get(m)) or isinstance(r.get(m), bool)}
        (varying if len(vals) > 1 else constant).append(m)
    rep.heading("Metrics over the ok cases")
    summ = []
    for m in numeric:
        vals = [float(r[m]) for r in ok if is_number(r.get(m)) or isinstance(r.get(m), bool)]
        mu, sd = _stats(vals)
        summ.append([m, len(vals), mu, sd, min(vals), max(vals)])
    if summ:
        rep.table(["metric", "n", "mean", "std", "min", "max"], summ)
    else:
        rep.paragraph("No numeric metrics (the campaign's stages wrote none).", "note")
    if params and varying:
        rep.heading("Metrics against swept parameters")
        rep.paragraph("Dots: cases; markers and bars: mean and ±1 std over the cases with the same values "
                      "(the Monte Carlo repetitions); a line per combination of the other swept parameters.", "note")
        for n_fig, m in enumerate(varying):
            if n_fig >= MAX_FIGURES:
                rep.paragraph(f"{len(varying) - MAX_FIGURES} more varying metrics not plotted.", "note")
                break
            fig, axes = plt.subplots(1, len(params), figsize=(3.6 * len(params) + 0.6, 2.8), squeeze=False)
            for ax, p in zip(axes[0], params):
                _panel(ax, ok, m, p, [o for o in params if o != p])
            axes[0][0].set_ylabel(m, fontsize=8)
            fig.suptitle(m, fontsize=9)
            fig.tight_layout()
            rep.figure(fig, f"{m} against {', '.join(params)}", name=f"{m}.png")
    elif not params and varying:
        rep.paragraph("No swept parameters: the spread above is over the Monte Carlo repetitions.", "note")
    if constant:
        rep.paragraph("Constant over all ok cases: " + ", ".join(constant), "note")
    return rep


def write_report(dir: Path | str, html_path: Path | str | None = None) -> Path:
    rep = build_report(dir)
    path = Path(html_path) if html_path else Path(dir) / "report.html"
    write_text_atomic(path, rep.render())
    return path
