"""A self-contained HTML report: figures embedded as base64 PNG, tables, no external resources.

A tiny inline script records, on load, how many images decoded and any script error into
attributes of <body> (`data-images-ok`, `data-images-total`, `data-errors`), so a headless browser
(`chromium --headless --dump-dom`) can check the page without a driver. Interactive views
(`interactive`: a plotly figure as a dict) are drawn by plotly.js, inlined once in the page's head
when the report has any (the file still opens offline); when they have been drawn the script also
records `data-views-total`, `data-views-ok` (views whose WebGL canvas exists and whose rendered image
is not blank: at least 8 distinct colours) and `data-views-done`.

Verdict marks (`Mark`, `banner`) use the stylesheet's pass / warn / fail / skip classes.

Figures can be queued (`figure_job`: the function that builds the Figure and its arguments;
`figure_series` + `figure_slot`: several figures from one call, e.g. one figure redrawn) and rendered
together (`render_figures`): in forked worker processes when this process's share of the CPUs
(`cpu_share`: its affinity mask, capped by a campaign worker's HDTSIM_WORKER_THREADS) has at least two
idle CPUs and this process is not itself a pool worker (a campaign's workers already use the cores),
else here, one after the other. A report given a `FigurePool` hands each figure to a worker the moment
it is queued (the validate stage forks the pool before grading). The PNG bytes are the same either way
(the same matplotlib, state and code draw them); the page keeps the queued order.
"""
from __future__ import annotations

import base64
import html
import io
import multiprocessing
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from hdtsim.core.cpus import WORKER_THREADS_ENV, cpu_share  # noqa: F401 (the names validation used before)
from hdtsim.core.cpus import idle_cpus as _idle_cpus  # the one measurement, shared with pipeline/

_STYLE = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1100px;color:#222;
line-height:1.45;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em} h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em} th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3} td.l,th.l{text-align:left} figure{margin:1em 0} figcaption{font-size:.9em;color:#555}
img{max-width:100%;height:auto;border:1px solid #eee} .note{color:#555;font-size:.92em} .bad{color:#b00} .good{color:#060}
.mark{font-weight:600;white-space:nowrap;text-align:left} .pass{color:#060} .fail{color:#b00} .warn{color:#a60} .skip{color:#777}
td.reason{text-align:left;font-size:.88em;color:#444;max-width:34em}
.banner{border:2px solid #ccc;border-radius:6px;padding:.7em 1em;margin:1em 0;background:#fafafa}
.banner.pass{border-color:#2a2;background:#f2fbf2} .banner.warn{border-color:#d90;background:#fff9ec}
.banner.fail{border-color:#c22;background:#fdf1f1} .banner h2{border:none;margin:.1em 0 .4em 0}
.banner .counts span{display:inline-block;margin-right:1.2em;font-size:1.1em;font-weight:600}
.banner ul{margin:.3em 0 .3em 1.2em;padding:0;font-size:.92em} .site{font-size:1.15em;margin:.5em 0;padding:.4em .6em;
border-left:6px solid #ccc;background:#fff} .site.pass{border-color:#2a2} .site.fail{border-color:#c22}
.site.warn{border-color:#d90} .site.skip{border-color:#999} .view{width:100%;min-height:520px;border:1px solid #eee}
"""

_CHECK_SCRIPT = """
<script>
(function(){
  var errs=[];
  window.addEventListener('error',function(e){errs.push(String(e.message||e));document.body.setAttribute('data-errors',errs.join(' | '));});
  var ce=console.error;console.error=function(){errs.push([].slice.call(arguments).join(' '));
    document.body.setAttribute('data-errors',errs.join(' | '));ce.apply(console,arguments);};
  window.__hdtViews=[];
  function colours(url,done){var img=new Image();img.onload=function(){var c=document.createElement('canvas');
    c.width=img.width;c.height=img.height;var x=c.getContext('2d');x.drawImage(img,0,0);
    var d=x.getImageData(0,0,c.width,c.height).data,seen={},n=0;
    for(var i=0;i<d.length&&n<64;i+=16){var k=d[i]+','+d[i+1]+','+d[i+2];if(!seen[k]){seen[k]=1;n++;}}done(n);};
    img.onerror=function(){done(0);};img.src=url;}
  window.addEventListener('load',function(){
    var imgs=document.images,ok=0;
    for(var i=0;i<imgs.length;i++){if(imgs[i].complete&&imgs[i].naturalWidth>0)ok++;}
    document.body.setAttribute('data-images-ok',String(ok));
    document.body.setAttribute('data-images-total',String(imgs.length));
    document.body.setAttribute('data-errors',errs.join(' | '));
    var views=window.__hdtViews,nv=document.querySelectorAll('div.view').length,vok=0,left=views.length;
    document.body.setAttribute('data-views-total',String(nv));
    function finish(){document.body.setAttribute('data-views-ok',String(vok));document.body.setAttribute('data-views-done','1');
      document.body.setAttribute('data-errors',errs.join(' | '));}
    if(!left){finish();return;}
    views.forEach(function(p){Promise.resolve(p).then(function(gd){
        var gl=0,cs=gd.querySelectorAll('canvas');
        for(var i=0;i<cs.length;i++){if(cs[i].width>0&&cs[i].height>0)gl++;}
        if(!gl){throw new Error('no canvas in view '+gd.id);}
        return Plotly.toImage(gd,{format:'png',width:480,height:320});
      }).then(function(url){colours(url,function(n){if(n>=8)vok++;if(--left===0)finish();});},
        function(e){errs.push('view: '+e);if(--left===0)finish();});});
  });
})();
</script>
"""


PNG_COMPRESS_LEVEL = 3  # zlib level of the report's PNGs (issue 16, docs/metrics.md "Speed")


def figure_png(fig, dpi: int = 110, close: bool = True) -> bytes:
    """The figure as PNG bytes, then closed. A figure laid out by validation.figures.fixed_layout is
    saved as laid out, as an RGB PNG (the canvas is opaque: the same pixels as matplotlib's RGBA PNG,
    whose alpha is 255 everywhere) at zlib level PNG_COMPRESS_LEVEL: 0.36 s instead of 0.54 s of CPU for
    a report's 13 figures and about the same bytes (matplotlib's RGBA at level 6); a figure with any
    transparent pixel keeps its alpha. Any other figure is cropped to its drawn extent
    (bbox_inches="tight", one more draw) and saved by matplotlib."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    if getattr(fig, "hdt_fixed_layout", False):
        raw = io.BytesIO()
        fig.savefig(raw, format="rgba", dpi=dpi)  # the same draw as savefig(png), its pixels unencoded
        w = int(fig.get_figwidth() * dpi)
        rgba = np.frombuffer(raw.getvalue(), np.uint8).reshape(-1, w, 4)
        from PIL import Image

        img = Image.fromarray(np.ascontiguousarray(rgba[..., :3])) if (rgba[..., 3] == 255).all() \
            else Image.fromarray(rgba, "RGBA")
        img.save(buf, format="png", dpi=(dpi, dpi), compress_level=PNG_COMPRESS_LEVEL)
    else:
        fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight", metadata={"Software": None})
    if close:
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

    @property
    def key(self) -> str | None:
        return self.name

    def render(self) -> bytes:
        return self.png()


@dataclass(frozen=True)
class FigureSeriesJob:
    """Several figures from one call: fn(*args, **kwargs) yields Figures (possibly one figure redrawn,
    e.g. validation.figures.maps_figures), each saved before the next is asked for. Its figures take
    their places in the page through `FigureSlot`s."""

    fn: Callable[..., Any]
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    captions: tuple = ()
    names: tuple = ()
    weight: float = 1.0

    @property
    def key(self) -> str:
        return "+".join(str(n) for n in self.names)

    def render(self) -> list[bytes]:
        out, figs = [], []
        try:
            for fig in self.fn(*self.args, **self.kwargs):
                figs.append(fig)
                out.append(figure_png(fig, close=False))
        finally:
            import matplotlib.pyplot as plt

            for fig in {id(f): f for f in figs}.values():
                plt.close(fig)
        return out


@dataclass(frozen=True)
class FigureSlot:
    """The place of figure `index` of a FigureSeriesJob in the page."""

    job: FigureSeriesJob
    index: int


# seconds to wait for one figure from the pool (a figure takes < 1 s here; a lost worker never answers)
POOL_ANSWER_S = 300.0
_FORKED_JOBS: list[FigureJob] = []  # the jobs a forked worker reads (inherited, not pickled)


def _render_forked(i: int):
    return _FORKED_JOBS[i].render()


def figure_workers(n_jobs: int) -> int:
    """How many processes draw `n_jobs` figures: one per idle CPU of this process's share
    (`cpu_share`: its affinity mask, capped by a campaign worker's thread share), at most one per job;
    1 (draw here) in a worker process of a pool or campaign, where fork is unavailable, where the share
    is one CPU, or where fewer than two of its CPUs are idle (`_idle_cpus`, rounded): forked workers
    then only add their own cost (measured, docs/metrics.md "Speed (issue 16)")."""
    ids, cpus = cpu_share()
    if (n_jobs < 2 or cpus < 2 or "fork" not in multiprocessing.get_all_start_methods()
            or multiprocessing.parent_process() is not None or multiprocessing.current_process().daemon):
        return 1
    idle = _idle_cpus(cpu_ids=ids)
    workers = min(cpus, n_jobs) if idle is None else min(cpus, n_jobs, int(idle + 0.5))
    return workers if workers >= 2 else 1


def render_pngs(jobs: Sequence[FigureJob | FigureSeriesJob], workers: int | None = None) -> list:
    """The PNG bytes of every job (a list of them for a FigureSeriesJob), in order (forked workers per
    `figure_workers`, else serially)."""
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
    return [job.render() for job in jobs]


def _render_job(job):
    return job.render()


def _same(a: Any, b: Any) -> bool:
    """The same figure inputs: arrays by identity (the very arrays, not equal copies), containers
    element by element, anything else by ==."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return a is b
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001 - incomparable: not the same
        return False


class FigurePool:
    """Forked workers that draw figures while this process goes on (issue 16): `submit` hands a job
    to the next free worker at once (the job is pickled: the pool may be forked before its data
    exist, e.g. at the start of the validate stage, so that the hazard-map figures, which need only
    the maps, are drawn while the grading runs); `png` returns a job's bytes, waiting for its worker,
    or draws it here if it was never submitted. A job submitted again under the same name with the
    same inputs (`_same`) is not drawn twice. The bytes are those of `FigureJob.png` in this process
    (the same code and state in a fork; tests/test_fast_paths.py). workers <= 1: no pool, every job
    is drawn here when its bytes are asked for. A context manager: leaving it ends the workers."""

    def __init__(self, workers: int):
        self.workers = int(workers)
        self._pool = None
        self._submitted: dict[str, tuple[FigureJob, Any]] = {}
        if self.workers > 1:
            try:
                self._pool = multiprocessing.get_context("fork").Pool(self.workers)
            except OSError:  # no fork (resource limits): draw here
                self.workers = 1

    def _prior(self, job):
        prior = self._submitted.get(job.key) if job.key is not None else None
        if (prior is not None and type(prior[0]) is type(job) and prior[0].fn is job.fn
                and _same((prior[0].args, prior[0].kwargs), (job.args, job.kwargs))):
            return prior[1]
        return None

    def submit(self, job: FigureJob | FigureSeriesJob) -> None:
        if self._pool is None or job.key is None or self._prior(job) is not None:
            return
        self._submitted[job.key] = (job, self._pool.apply_async(_render_job, (job,)))

    def png(self, job: FigureJob | FigureSeriesJob):
        """job.render()'s result: the PNG bytes (a list of them for a FigureSeriesJob). Drawn here
        instead when the pool's answer fails: a job that could not be sent (not picklable), a figure
        that raised (drawn here it raises the same error, as the serial path would), or no answer
        within POOL_ANSWER_S (a worker lost: a multiprocessing.Pool never answers for a killed worker's
        job, so the pool is stopped and every later figure is drawn here)."""
        prior = self._prior(job)
        if prior is None:
            return job.render()
        try:
            return prior.get(timeout=POOL_ANSWER_S)
        except multiprocessing.TimeoutError:
            self._stop()
        except Exception:  # noqa: BLE001 -- drawn here: its own error, if any, is raised by render()
            pass
        return job.render()

    def _stop(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None
        self._submitted.clear()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool.join()
            self._pool = None

    def __enter__(self) -> "FigurePool":
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is not None:
            self._stop()
        self.close()


MARK_TEXT = {"pass": "✔ pass", "warn": "! warn", "fail": "✘ FAIL", "skip": "– skip"}


@dataclass(frozen=True)
class Mark:
    """A table cell that shows a verdict (pass / warn / fail / skip) in its class's colour."""

    status: str

    def html(self) -> str:
        return html.escape(MARK_TEXT.get(self.status, self.status))


@dataclass(frozen=True)
class Reason:
    """A left-aligned table cell of explanatory text."""

    text: str


def _cell(v: Any, left: bool) -> str:
    if isinstance(v, Mark):
        extra = {"pass": " good", "fail": " bad"}.get(v.status, "")  # the stylesheet's good/bad colours
        return f'<td class="mark {html.escape(v.status)}{extra}" data-status="{html.escape(v.status)}">{v.html()}</td>'
    if isinstance(v, Reason):
        return f'<td class="reason">{html.escape(v.text)}</td>'
    return f'<td class="{"l" if left else ""}">{fmt(v)}</td>'


def plotly_bundle() -> str:
    """plotly.js, minified, from the installed plotly package (inlined once per report)."""
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "–"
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
    views: int = 0  # interactive views: plotly.js is inlined when there is at least one
    pool: FigurePool | None = field(default=None, repr=False)  # draws queued figures at once (FigurePool)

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
            body.append("<tr>" + "".join(_cell(v, i < left_cols) for i, v in enumerate(r)) + "</tr>")
        self.parts.append(f"<table><tr>{th}</tr>{''.join(body)}</table>")

    def banner(self, overall: str, counts: dict[str, int], lines: Sequence[tuple[str, str]],
               sites: Sequence[tuple[str, str, str]] = (), title: str = "Verdict") -> None:
        """The summary at the top: the overall mark, the counts (data-pass, data-warn, data-fail,
        data-skip hold the numbers), the chosen sites (status, heading, text) and lines (status, text)
        listing what failed, warned and was skipped with why."""
        c = {k: int(counts.get(k, 0)) for k in ("pass", "warn", "fail", "skip")}
        data = " ".join(f'data-{k}="{v}"' for k, v in c.items())
        out = [f'<div id="verdict-banner" class="banner {html.escape(overall)}" data-overall="{html.escape(overall)}" {data}>',
               f'<h2>{html.escape(title)}: <span class="{html.escape(overall)}">{html.escape(MARK_TEXT.get(overall, overall))}</span></h2>',
               '<div class="counts">' + "".join(f'<span class="{k}" data-count="{k}">{v} {w}</span>' for k, v, w in
                                              (("pass", c["pass"], "passed"), ("warn", c["warn"], "warned"),
                                               ("fail", c["fail"], "failed"), ("skip", c["skip"], "skipped"))) + "</div>"]
        for status, head, text in sites:
            out.append(f'<div class="site {html.escape(status)}" data-status="{html.escape(status)}"><b>{html.escape(head)}: '
                       f'<span class="{html.escape(status)}">{html.escape(MARK_TEXT.get(status, status))}</span></b> '
                       f"{html.escape(text)}</div>")
        for status in ("fail", "warn", "skip"):
            items = [t for s, t in lines if s == status]
            if items:
                word = {"fail": "Failed", "warn": "Warnings", "skip": "Skipped"}[status]
                out.append(f'<p class="{status}"><b>{word}</b></p><ul class="{status}">'
                           + "".join(f"<li>{html.escape(t)}</li>" for t in items) + "</ul>")
        out.append("</div>")
        self.parts.append("".join(out))

    def interactive(self, figure: dict, caption: str, name: str) -> None:
        """An interactive plotly view of `figure` ({"data", "layout"}), drawn in the browser."""
        import json

        vid = "view-" + "".join(ch if ch.isalnum() else "-" for ch in name)
        spec = json.dumps(figure, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
        self.views += 1
        self.parts.append(
            f'<figure><div id="{vid}" class="view" data-view="{html.escape(name)}"></div>'
            f"<script>(function(){{var s={spec};window.__hdtViews.push(Plotly.newPlot('{vid}',s.data,s.layout,"
            f"{{responsive:true,displaylogo:false}}));}})();</script>"
            f"<figcaption>{html.escape(caption)} (interactive: drag to rotate, scroll to zoom, click the legend "
            f"to hide a layer)</figcaption></figure>")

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
        job = FigureJob(fn, tuple(args), kwargs, caption, name, weight)
        self.parts.append(job)
        if self.pool is not None:
            self.pool.submit(job)

    def figure_series(self, fn: Callable[..., Any], args: tuple = (), captions: Sequence[str] = (),
                      names: Sequence[str] = (), weight: float = 1.0, **kwargs: Any) -> FigureSeriesJob:
        """A FigureSeriesJob (fn yields one figure per name), drawn by `render_figures` (submitted to the
        report's pool at once); place its figures with `figure_slot`."""
        job = FigureSeriesJob(fn, tuple(args), kwargs, tuple(captions), tuple(names), weight)
        if self.pool is not None:
            self.pool.submit(job)
        return job

    def figure_slot(self, job: FigureSeriesJob, index: int) -> None:
        """Figure `index` of `job` at this place of the page."""
        self.parts.append(FigureSlot(job, index))

    def render_figures(self, workers: int | None = None) -> None:
        """Draw the queued figures into their places: from the report's pool (FigurePool) when it has
        one, else render_pngs (forked workers per figure_workers, or here)."""
        slots = [i for i, p in enumerate(self.parts) if isinstance(p, (FigureJob, FigureSlot))]
        jobs: list = []
        for i in slots:
            job = self.parts[i].job if isinstance(self.parts[i], FigureSlot) else self.parts[i]
            if not any(j is job for j in jobs):
                jobs.append(job)
        out = [self.pool.png(j) for j in jobs] if self.pool is not None else render_pngs(jobs, workers)
        for i in slots:
            p = self.parts[i]
            job = p.job if isinstance(p, FigureSlot) else p
            res = out[next(k for k, j in enumerate(jobs) if j is job)]
            if isinstance(p, FigureSlot):
                self.parts[i] = self._figure_html(res[p.index], job.captions[p.index], job.names[p.index])
            else:
                self.parts[i] = self._figure_html(res, job.caption, job.name)

    def render(self) -> str:
        self.render_figures()
        sub = f'<p class="note">{html.escape(self.subtitle)}</p>' if self.subtitle else ""
        lib = f"<script>{plotly_bundle()}</script>" if self.views else ""
        return ("<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
                f"<title>{html.escape(self.title)}</title><style>{_STYLE}</style>{lib}</head><body>"
                f"{_CHECK_SCRIPT}<h1>{html.escape(self.title)}</h1>{sub}{''.join(self.parts)}</body></html>\n")
