"""A self-contained HTML report: figures embedded as base64 PNG, tables, no external resources.

A tiny inline script records, on load, how many images decoded and any script error into
attributes of <body> (`data-images-ok`, `data-images-total`, `data-errors`), so a headless browser
(`chromium --headless --dump-dom`) can check the page without a driver.

Figures can be queued (`figure_job`: the function that builds the Figure and its arguments) and
rendered together (`render_figures`): in forked worker processes when the machine has more than one
CPU and this process is not itself a worker (a campaign's workers already use the cores), else
here, one after the other. The PNG bytes are the same either way (the same matplotlib, state and
code draw them); the page keeps the queued order.
"""
from __future__ import annotations

import base64
import html
import io
import multiprocessing
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

_STYLE = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1100px;color:#222;
line-height:1.45;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em} h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em} th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3} td.l,th.l{text-align:left} figure{margin:1em 0} figcaption{font-size:.9em;color:#555}
img{max-width:100%;height:auto;border:1px solid #eee} .note{color:#555;font-size:.92em} .bad{color:#b00} .good{color:#060}
"""

_CHECK_SCRIPT = """
<script>
(function(){
  var errs=[];
  window.addEventListener('error',function(e){errs.push(String(e.message||e));document.body.setAttribute('data-errors',errs.join(' | '));});
  var ce=console.error;console.error=function(){errs.push([].slice.call(arguments).join(' '));
    document.body.setAttribute('data-errors',errs.join(' | '));ce.apply(console,arguments);};
  window.addEventListener('load',function(){
    var imgs=document.images,ok=0;
    for(var i=0;i<imgs.length;i++){if(imgs[i].complete&&imgs[i].naturalWidth>0)ok++;}
    document.body.setAttribute('data-images-ok',String(ok));
    document.body.setAttribute('data-images-total',String(imgs.length));
    document.body.setAttribute('data-errors',errs.join(' | '));
  });
})();
</script>
"""


def figure_png(fig, dpi: int = 110) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", metadata={"Software": None})
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


@dataclass(frozen=True)
class FigureJob:
    """A figure to draw later: fn(*args, **kwargs) returns a matplotlib Figure."""

    fn: Callable[..., Any]
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    caption: str = ""
    name: str | None = None
    weight: float = 1.0  # relative drawing cost: the heaviest are started first

    def png(self) -> bytes:
        return figure_png(self.fn(*self.args, **self.kwargs))


_FORKED_JOBS: list[FigureJob] = []  # the jobs a forked worker reads (inherited, not pickled)


def _render_forked(i: int) -> bytes:
    return _FORKED_JOBS[i].png()


def figure_workers(n_jobs: int) -> int:
    """How many processes draw `n_jobs` figures: one per CPU available to this process, at most one
    per job; 1 (draw here) in a worker process of a pool or campaign, or where fork is unavailable."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    if (n_jobs < 2 or cpus < 2 or "fork" not in multiprocessing.get_all_start_methods()
            or multiprocessing.parent_process() is not None or multiprocessing.current_process().daemon):
        return 1
    return min(cpus, n_jobs)


def render_pngs(jobs: Sequence[FigureJob], workers: int | None = None) -> list[bytes]:
    """The PNG bytes of every job, in order (forked workers per `figure_workers`, else serially)."""
    global _FORKED_JOBS
    workers = figure_workers(len(jobs)) if workers is None else workers
    if workers > 1:
        _FORKED_JOBS = list(jobs)
        order = sorted(range(len(jobs)), key=lambda i: -jobs[i].weight)  # longest first: balanced workers
        try:
            with multiprocessing.get_context("fork").Pool(workers) as pool:
                pngs = pool.map(_render_forked, order, chunksize=1)
            out: list[bytes] = [b""] * len(jobs)
            for i, png in zip(order, pngs):
                out[i] = png
            return out
        except OSError:  # no fork (resource limits): draw here
            pass
        finally:
            _FORKED_JOBS = []
    return [job.png() for job in jobs]


def fmt(v: Any, digits: int = 3) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v != v:
            return "–"
        return f"{v:.{digits}g}" if abs(v) < 1e-3 or abs(v) >= 1e4 else f"{v:.{digits}f}"
    return html.escape(str(v))


@dataclass
class HtmlReport:
    title: str
    subtitle: str = ""
    parts: list[str] = field(default_factory=list)
    pngs: dict[str, bytes] = field(default_factory=dict)

    def heading(self, text: str) -> None:
        self.parts.append(f"<h2>{html.escape(text)}</h2>")

    def paragraph(self, text: str, cls: str = "") -> None:
        c = f' class="{cls}"' if cls else ""
        self.parts.append(f"<p{c}>{html.escape(text)}</p>")

    def raw(self, fragment: str) -> None:
        self.parts.append(fragment)

    def table(self, header: Sequence[str], rows: Sequence[Sequence[Any]], left_cols: int = 1) -> None:
        th = "".join(f'<th class="{"l" if i < left_cols else ""}">{html.escape(str(h))}</th>' for i, h in enumerate(header))
        body = []
        for r in rows:
            body.append("<tr>" + "".join(f'<td class="{"l" if i < left_cols else ""}">{fmt(v)}</td>'
                                         for i, v in enumerate(r)) + "</tr>")
        self.parts.append(f"<table><tr>{th}</tr>{''.join(body)}</table>")

    def figure(self, fig_or_png, caption: str, name: str | None = None) -> None:
        png = fig_or_png if isinstance(fig_or_png, (bytes, bytearray)) else figure_png(fig_or_png)
        self.parts.append(self._figure_html(bytes(png), caption, name))

    def _figure_html(self, png: bytes, caption: str, name: str | None) -> str:
        if name:
            self.pngs[name] = png
        b64 = base64.b64encode(png).decode("ascii")
        return (f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{b64}">'
                f"<figcaption>{html.escape(caption)}</figcaption></figure>")

    def figure_job(self, fn: Callable[..., Any], args: tuple = (), caption: str = "", name: str | None = None,
                   weight: float = 1.0, **kwargs: Any) -> None:
        """Queue a figure (drawn by `render_figures`) at this place of the page; `weight`: its relative
        drawing cost (scheduling only)."""
        self.parts.append(FigureJob(fn, tuple(args), kwargs, caption, name, weight))

    def render_figures(self, workers: int | None = None) -> None:
        """Draw the queued figures (see render_pngs) into their places."""
        slots = [i for i, p in enumerate(self.parts) if isinstance(p, FigureJob)]
        pngs = render_pngs([self.parts[i] for i in slots], workers)
        for i, png in zip(slots, pngs):
            job = self.parts[i]
            self.parts[i] = self._figure_html(png, job.caption, job.name)

    def render(self) -> str:
        self.render_figures()
        sub = f'<p class="note">{html.escape(self.subtitle)}</p>' if self.subtitle else ""
        return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(self.title)}</title><style>{_STYLE}</style></head><body>"
                f"{_CHECK_SCRIPT}<h1>{html.escape(self.title)}</h1>{sub}{''.join(self.parts)}</body></html>\n")
