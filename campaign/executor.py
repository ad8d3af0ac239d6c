"""Running a campaign's cases: a local process pool ('spawn': Mitsuba/Dr.Jit and OCC are not fork-safe
once imported) or a Dask distributed cluster; resumable, crash-safe, failures recorded.

DIR/
  campaign.json        the campaign and its cases (id, sweep point, repetition, seed, parameters)
  results.parquet      one row per case (campaign.results), rewritten as cases finish and at the end
  events.jsonl         one line per finished case (status, seconds, worker), appended by the campaign process
  cases/<case_id>/     a run directory each; done only when its manifest.json exists
      result.json      the case's row, written right after the run (before any pruning)
      error.json       a failed case's error and traceback (the case has no manifest; a restart redoes it)

A restart skips the cases whose manifest exists and redoes the others from scratch (their leftovers
are removed first; a case is written through its staging directory `cases/<case_id>.partial/` and put
in place by one rename, so a case directory with a manifest is always whole). DIR holds one campaign:
a different campaign file (another case list) is refused unless `overwrite`. Workers die with the
campaign process: each local worker asks the kernel for SIGKILL when its parent dies
(prctl(PR_SET_PDEATHSIG)) and also polls its parent pid, so a `kill -9` of the campaign process alone
leaves no worker writing into DIR. A case that raises is recorded as failed and the others go on. `keep: metrics`
deletes the bulky files of a case only after its result.json is safely on disk.

Work shared by cases: targets are built once per distinct target section, in a warm-up step before
the cases are dispatched, into the content-hash cache (`targets.build.ensure_cached`, HDTSIM_CACHE)
that every worker reads; a worker is a long-lived process, so any in-process cache (a Mitsuba scene
keyed by content hash) serves every case that worker runs.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

from hdtsim.core.cpus import WORKER_THREADS_ENV, usable_cpus  # noqa: F401 (WORKER_THREADS_ENV: also read by tests)
from hdtsim.campaign.results import RESULTS, case_metrics, write_results
from hdtsim.campaign.sweep import Case, Expansion
from hdtsim.core.rundir import write_json_atomic

# worker-side figures of a case, written to events.jsonl (not to results.parquet: they describe the
# machine's run, not the case's result)
_EVENT_STATS = ("t_start", "t_end", "cpu_s", "rss_mb", "peak_rss_mb", "threads")
BULKY = ("truth/*.ply", "truth/*.step", "sensors/digicam/**/*.png", "sensors/digicam/**/*.exr",
         "sensors/lidar*.parquet", "products/points_*.parquet", "**/*.las")
# test hook: a comma-separated list of case indices (or ids) whose run raises (documented in docs/campaigns.md)
FAULT_ENV = "HDTSIM_CAMPAIGN_FAULT_CASES"


# --------------------------------------------------------------------------------------- worker side

def task_of(case: Case, out: Path, keep: str) -> dict[str, Any]:
    return {"case_id": case.case_id, "index": case.index, "point": case.point, "rep": case.rep,
            "seed": case.seed, "params": case.params, "config": case.config, "stages": case.stages,
            "case_dir": str(Path(out) / "cases" / case.case_id), "keep": keep}


def _row(task: dict[str, Any], status: str, **kw: Any) -> dict[str, Any]:
    row = {k: task[k] for k in ("case_id", "index", "point", "rep", "seed", "params")}
    row.update(status=status, error=None, traceback=None, elapsed_s=None, metrics={})
    row.update(kw)
    return row


def done_row(task: dict[str, Any]) -> dict[str, Any] | None:
    """The row of a completed case (manifest present), or None when the case is not done."""
    root = Path(task["case_dir"])
    if not (root / "manifest.json").exists():
        return None
    res = root / "result.json"
    if res.exists():
        try:
            stored = json.loads(res.read_text())
            row = _row(task, "ok", elapsed_s=stored.get("elapsed_s"), metrics=stored.get("metrics", {}))
            return row
        except (OSError, ValueError):
            pass
    # killed between the manifest and result.json: the run directory is intact (pruning comes later)
    row = _row(task, "ok", metrics=case_metrics(root))
    write_json_atomic(res, {k: row[k] for k in ("case_id", "elapsed_s", "metrics")})
    return row


def prune(root: Path) -> list[str]:
    removed = []
    for pattern in BULKY:
        for p in sorted(root.glob(pattern)):
            if p.is_file():
                p.unlink()
                removed.append(p.relative_to(root).as_posix())
    return removed


def _injected_fault(task: dict[str, Any]) -> bool:
    spec = os.environ.get(FAULT_ENV, "")
    keys = {s.strip() for s in spec.split(",") if s.strip()}
    return str(task["index"]) in keys or task["case_id"] in keys


def die_with_parent(parent_pid: int | None = None, poll_s: float = 1.0) -> None:
    """Make this process exit when `parent_pid` (default: its parent now) dies: the kernel's parent-death
    signal (Linux prctl PR_SET_PDEATHSIG, SIGKILL) and, everywhere, a daemon thread polling the parent
    pid. The worker initializer of the local pool; run on Dask workers and nannies too."""
    parent = os.getppid() if parent_pid is None else int(parent_pid)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            PR_SET_PDEATHSIG = 1
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent or parent <= 1:  # the parent died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="hdtsim-parent-watch", daemon=True).start()


def rss_mb() -> float:
    """This process's resident set size now (MB = 2**20 bytes): /proc/self/statm on Linux, else psutil."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except (OSError, ValueError, IndexError):
        import psutil

        return psutil.Process().memory_info().rss / 2 ** 20


def peak_rss_mb() -> float:
    """This process's peak resident set size so far (MB): VmHWM of /proc/self/status on Linux (this
    program's own: getrusage's ru_maxrss also counts the RSS the parent had when it forked the process
    that exec'd into a spawned worker: 660 MB in a benchmark's campaign process), else ru_maxrss."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 2 ** 10
    except (OSError, ValueError, IndexError):
        pass
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2 ** 20 if sys.platform == "darwin" else peak / 2 ** 10


def _worker_stats(row: dict[str, Any], t_wall0: float, cpu0: float) -> dict[str, Any]:
    """The worker's side of a case (events.jsonl; docs/campaigns.md "Memory", "Scaling"): its pid, the
    epoch seconds it started and ended the case, its CPU seconds (all threads), and the process's RSS
    after the case and its peak. No garbage collection is forced first: a full gc.collect() of a worker's
    heap (Mitsuba, Dr.Jit, numba objects) cost 0.44 s a case (cProfile, small scan cases, load ~10)."""
    threads = {}
    if "numba" in sys.modules:
        threads["numba"] = sys.modules["numba"].get_num_threads()
    if "drjit" in sys.modules:
        threads["drjit"] = sys.modules["drjit"].thread_count()
    row.update(pid=os.getpid(), t_start=t_wall0, t_end=time.time(), cpu_s=time.process_time() - cpu0,
               rss_mb=rss_mb(), peak_rss_mb=peak_rss_mb(), threads=threads)
    return row


def worker_threads(workers: int, cpus: int | None = None) -> int | None:
    """The compute threads each of `workers` worker processes on one machine should use: the cores
    shared out (at least 1), or None (no limit) for a single worker. A case's numba kernels and Dr.Jit
    casts each start a thread per core; with every worker doing so, W workers on C cores run W*C
    threads that preempt one another (docs/campaigns.md, "Running": threads per worker)."""
    cpus = usable_cpus() if cpus is None else cpus
    return None if workers <= 1 else max(1, cpus // workers)


_DRJIT_THREADS: int | None = None  # a Dr.Jit thread limit still to apply in this worker (limit_threads)
_RENDERING_STAGES = {"scan", "digicam"}


def limit_threads(threads: int | None, drjit: bool = True) -> dict[str, int]:
    """In a worker: cap numba's and Dr.Jit's thread pools at `threads` (None: leave them). numba reads
    NUMBA_NUM_THREADS when it is first imported (a spawned worker has not imported it yet; if it has,
    numba.set_num_threads caps this thread's parallel regions); Dr.Jit's pool is resized now. Outputs do
    not depend on it: the LIDAR kernels and the receiver noise are thread-count independent (tested) and
    Dr.Jit computes each ray on its own; docs/campaigns.md states the byte-for-byte check."""
    if not threads:
        os.environ.pop(WORKER_THREADS_ENV, None)  # no share: not an earlier campaign's, in a long-lived worker
        return {}
    global _DRJIT_THREADS
    # the worker's share of the cores, for the parts of a case that start processes or threads of their
    # own (validation.html.figure_workers: the report's forked figures)
    os.environ[WORKER_THREADS_ENV] = str(int(threads))
    if "numba" in sys.modules:  # its pool size is fixed now: a changed NUMBA_NUM_THREADS would make
        import numba            # every later compile in this process fail, so only the regions are capped

        numba.set_num_threads(min(int(threads), numba.config.NUMBA_NUM_THREADS))
    else:
        os.environ["NUMBA_NUM_THREADS"] = str(int(threads))
    if not drjit:  # applied by run_case before the first case that renders (no Mitsuba import for others)
        _DRJIT_THREADS = int(threads)
        return {"numba": int(threads)}
    _DRJIT_THREADS = None
    from hdtsim.render.variant import mitsuba

    mitsuba()  # Dr.Jit only through the variant chooser (it picks libLLVM before drjit is imported)
    import drjit as dr

    dr.set_thread_count(int(threads))
    return {"numba": int(os.environ["NUMBA_NUM_THREADS"]), "drjit": int(dr.thread_count())}


def init_local_worker(parent_pid: int, threads: int | None) -> None:
    """The local pool's worker initializer: die with the campaign process, then cap the threads (Dr.Jit's
    when the first case that renders starts)."""
    die_with_parent(parent_pid)
    limit_threads(threads, drjit=False)


def run_case(task: dict[str, Any]) -> dict[str, Any]:
    """Run one case into its run directory; never raises (a failure is a row with status 'failed')."""
    t_wall0, cpu0 = time.time(), time.process_time()
    row = done_row(task)
    if row is not None:
        row["skipped"] = True
        return row
    root = Path(task["case_dir"])
    if root.exists():  # an incomplete earlier attempt: start from scratch
        shutil.rmtree(root)
    t0 = time.perf_counter()
    try:
        from hdtsim.campaign.runner import run_scenario
        from hdtsim.campaign.scenario import Scenario

        if _injected_fault(task):
            raise RuntimeError(f"injected failure ({FAULT_ENV})")
        if _DRJIT_THREADS and (task["stages"] is None or _RENDERING_STAGES & set(task["stages"])):
            limit_threads(_DRJIT_THREADS)
        sc = Scenario.model_validate(task["config"])
        run_scenario(sc, root, stages=task["stages"], overwrite=True, command=f"campaign case {task['case_id']}")
    except BaseException as exc:  # noqa: BLE001 - a case's failure must not stop the campaign
        if isinstance(exc, KeyboardInterrupt):
            raise
        tb = traceback.format_exc()
        err = f"{type(exc).__name__}: {exc}"
        row = _row(task, "failed", error=err, traceback=tb, elapsed_s=time.perf_counter() - t0)
        try:
            root.mkdir(parents=True, exist_ok=True)
            write_json_atomic(root / "error.json", {"case_id": task["case_id"], "error": err, "traceback": tb,
                                                    "pid": os.getpid()})
        except OSError:
            pass
        return _worker_stats(row, t_wall0, cpu0)
    elapsed = time.perf_counter() - t0
    row = _row(task, "ok", elapsed_s=elapsed, metrics=case_metrics(root))
    write_json_atomic(root / "result.json", {k: row[k] for k in ("case_id", "elapsed_s", "metrics")})
    if task["keep"] == "metrics":
        prune(root)
    return _worker_stats(row, t_wall0, cpu0)


def prewarm_target(target_config: dict[str, Any]) -> str:
    """Build a target into the content-hash cache (no-op when cached); returns its key."""
    from hdtsim.targets.build import ensure_cached, target_key
    from hdtsim.targets.config import TargetConfig

    cfg = TargetConfig.model_validate(target_config)
    ensure_cached(cfg)
    return target_key(cfg)


# --------------------------------------------------------------------------------------- backends

class LocalBackend:
    """A pool of `workers` spawned processes; workers=0 runs in this process (debugging). `threads`: the
    compute threads of each worker ('auto': the cores shared out, `worker_threads`; None: no limit)."""

    name = "local"

    def __init__(self, workers: int | None = None, threads: int | str | None = "auto"):
        self.workers = (os.cpu_count() or 1) if workers is None else int(workers)
        self.threads = worker_threads(self.workers) if threads == "auto" else threads
        self.pool = None
        if self.workers > 0:
            import multiprocessing as mp

            self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"),
                                            initializer=init_local_worker, initargs=(os.getpid(), self.threads))

    def map_unordered(self, fn: Callable, items: list[Any]) -> Iterator[tuple[int, Any, BaseException | None]]:
        if self.pool is None:
            for i, it in enumerate(items):
                try:
                    yield i, fn(it), None
                except Exception as exc:  # noqa: BLE001
                    yield i, None, exc
            return
        futs = {self.pool.submit(fn, it): i for i, it in enumerate(items)}
        pending = set(futs)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in sorted(done, key=lambda f: futs[f]):
                exc = f.exception()
                yield futs[f], (None if exc else f.result()), exc

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend:
    """A Dask distributed cluster: `address` of a running scheduler, or 'local' for a LocalCluster of
    `workers` single-threaded worker processes. Case directories must be on a filesystem the workers
    share with this process."""

    name = "dask"

    def __init__(self, address: str, workers: int | None = None, threads: int | str | None = "auto"):
        from dask.distributed import Client, LocalCluster

        self.cluster = None
        self.threads = None
        if address == "local":
            n = workers or os.cpu_count() or 1
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=40)
            self.client = Client(self.cluster)
            # a LocalCluster's nannies are this process's children, its workers theirs: all die with it
            self.client.run(die_with_parent, nanny=True)
            self.client.run(die_with_parent)
            # the workers share this machine's cores (before warm_kernels imports numba on them)
            self.threads = worker_threads(n) if threads == "auto" else threads
            self.client.run(limit_threads, self.threads)
        else:
            self.client = Client(address)
        self.workers = len(self.client.scheduler_info().get("workers", {}))

    def check_shared_storage(self, out: Path) -> None:
        """Refuse a cluster whose workers cannot read and write `out` (the case directories are written by
        the workers where the client reads them): SharedStorageError names each such worker."""
        check_shared_storage(self.client, out)

    def warm_kernels(self) -> dict[str, float]:
        """Load (or, on a machine whose numba cache is empty, compile once) every numba kernel of the
        package on every worker before the first case: per worker the seconds it took (docs/campaigns.md)."""
        return {w: r for w, r in self.client.run(warm_worker_kernels).items()}

    def map_unordered(self, fn: Callable, items: list[Any]) -> Iterator[tuple[int, Any, BaseException | None]]:
        from dask.distributed import as_completed

        futs = [self.client.submit(fn, it, pure=False) for it in items]
        index = {f.key: i for i, f in enumerate(futs)}
        for f in as_completed(futs):
            i = index[f.key]
            try:
                yield i, f.result(), None
            except Exception as exc:  # noqa: BLE001 - e.g. a worker killed mid-case
                yield i, None, exc

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


class SharedStorageError(ValueError):
    """Workers of a Dask cluster that do not share the campaign directory's filesystem with the client."""


def probe_storage(probe: str, nonce: str) -> dict[str, Any]:
    """On a worker: can it read the client's probe file (the same contents: the same filesystem, not
    another one mounted at the same path) and write beside it?"""
    import socket

    p = Path(probe)
    host = socket.gethostname()
    try:
        seen = p.read_text()
    except OSError as exc:
        return {"host": host, "ok": False, "why": f"cannot read {p} ({exc.strerror or exc})"}
    if seen != nonce:
        return {"host": host, "ok": False, "why": f"{p} holds other contents: another filesystem at that path"}
    mine = p.with_name(f"{p.name}.{host}.{os.getpid()}")
    try:
        mine.write_text(nonce)
        mine.unlink()
    except OSError as exc:
        return {"host": host, "ok": False, "why": f"cannot write in {p.parent} ({exc.strerror or exc})"}
    return {"host": host, "ok": True, "why": ""}


def check_shared_storage(client: Any, out: Path) -> None:
    """Every worker of `client` must see `out` as this process does (a probe file with a random nonce,
    read back and written beside by each worker); otherwise SharedStorageError, before any case runs."""
    import secrets

    nonce = secrets.token_hex(16)
    probe = (out / "cases" / f".storage-probe-{nonce[:12]}").resolve()
    probe.write_text(nonce)
    try:
        answers = client.run(probe_storage, str(probe), nonce)
    finally:
        probe.unlink(missing_ok=True)
    bad = {w: a for w, a in answers.items() if not a["ok"]}
    if bad:
        lines = "; ".join(f"{w} on {a['host']}: {a['why']}" for w, a in sorted(bad.items()))
        raise SharedStorageError(
            f"{len(bad)} of {len(answers)} Dask worker(s) do not share the campaign directory {out} with this "
            f"process ({lines}). The workers write each case's run directory there: put DIR on a filesystem "
            "every worker mounts at the same path (NFS, a cluster filesystem), docs/campaigns.md 'Across machines'")


def warm_worker_kernels() -> float:
    """On a worker: every numba kernel of the package from the numba cache (compiled once when the
    machine's cache is empty); the seconds it took."""
    from hdtsim.lidarsim.precompile import precompile

    t0 = time.perf_counter()
    precompile()
    return time.perf_counter() - t0


def make_backend(workers: int | None = None, scheduler: str | None = None, threads: int | str | None = "auto"):
    return DaskBackend(scheduler, workers, threads) if scheduler else LocalBackend(workers, threads)


# --------------------------------------------------------------------------------------- campaign

@dataclass
class CampaignSummary:
    out: Path
    n_cases: int
    n_already_done: int = 0
    n_ok: int = 0
    n_failed: int = 0
    rows: list[dict[str, Any]] = field(default_factory=list)
    elapsed_s: float = 0.0
    backend: str = "local"
    workers: int = 0
    worker_warmup_s: dict[str, float] = field(default_factory=dict)  # Dask: per worker, loading the kernels
    worker_threads: int | None = None  # each worker's numba/Dr.Jit threads (None: not limited)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] == "failed"]


def write_campaign_json(exp: Expansion, out: Path) -> None:
    write_json_atomic(out / "campaign.json", _campaign_doc(exp))


class CampaignLocked(RuntimeError):
    pass


class CampaignMismatch(ValueError):
    """DIR holds another campaign (its campaign.json differs from the file's expansion)."""


def _campaign_doc(exp: Expansion) -> dict[str, Any]:
    return json.loads(json.dumps({
        "campaign": exp.campaign.model_dump(mode="json"), "params": exp.param_names,
        "cases": [{"case_id": c.case_id, "index": c.index, "point": c.point, "rep": c.rep, "seed": c.seed,
                   "params": c.params} for c in exp.cases]}, allow_nan=True))


def check_same_campaign(exp: Expansion, out: Path, overwrite: bool = False) -> None:
    """Refuse (CampaignMismatch) a campaign directory that holds another campaign, unless `overwrite`:
    then its campaign.json, table, events, report and cases are removed first (under the lock)."""
    out = Path(out)
    existing = out / "campaign.json"
    if not existing.exists() and not (out / RESULTS).exists() and not any((out / "cases").glob("*")):
        return
    mine = _campaign_doc(exp)
    theirs: Any = None
    try:
        theirs = json.loads(existing.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        pass
    if theirs == mine:
        return
    if overwrite:
        for name in ("campaign.json", RESULTS, "events.jsonl", "report.html"):
            (out / name).unlink(missing_ok=True)
        shutil.rmtree(out / "cases", ignore_errors=True)
        (out / "cases").mkdir(parents=True, exist_ok=True)
        return
    if isinstance(theirs, dict) and isinstance(theirs.get("cases"), list):
        ids = {c.get("case_id") for c in theirs["cases"] if isinstance(c, dict)}
        common = len(ids & {c["case_id"] for c in mine["cases"]})
        name = (theirs.get("campaign") or {}).get("name") if isinstance(theirs.get("campaign"), dict) else None
        what = (f"campaign {name!r} with {len(ids)} cases; the file expands to campaign "
                f"{exp.campaign.name!r} with {len(mine['cases'])} cases, {common} in common")
    else:
        what = "results of a campaign whose campaign.json is missing or unreadable"
    raise CampaignMismatch(f"{out}: holds another campaign ({what}); pass --overwrite to replace it, "
                           "or choose another --out")


def _lock(out: Path):
    import fcntl

    f = open(out / ".campaign.lock", "w")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise CampaignLocked(f"{out}: another campaign process is running on this directory") from None
    return f


def run_campaign(exp: Expansion, out: Path | str, workers: int | None = None, scheduler: str | None = None,
                 progress: Callable[[str, dict[str, Any], CampaignSummary], None] | None = None,
                 flush_every_s: float = 5.0, prewarm: bool = True, overwrite: bool = False,
                 threads: int | str | None = "auto") -> CampaignSummary:
    """Run (or resume) every case of an expanded campaign into `out`; returns the summary.

    progress(event, row, summary) is called with event 'start' (row = {}), 'skip' (already done),
    'ok' or 'failed' as cases finish. prewarm: build each distinct target into the cache before the
    cases are dispatched (so no two workers build the same one). A DIR that holds another campaign is
    refused (CampaignMismatch) unless `overwrite`. threads: each worker's compute threads ('auto': the
    machine's cores shared out among the local workers, LocalBackend; None: no limit)."""
    out = Path(out)
    (out / "cases").mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    t_start = time.perf_counter()
    try:
        check_same_campaign(exp, out, overwrite)
        write_campaign_json(exp, out)
        keep = exp.campaign.keep
        tasks = [task_of(c, out, keep) for c in exp.cases]
        summary = CampaignSummary(out, len(tasks))
        rows: dict[str, dict[str, Any]] = {}
        todo = []
        for t in tasks:
            r = done_row(t)
            if r is None:
                todo.append(t)
            else:
                rows[t["case_id"]] = r
        summary.n_already_done = summary.n_ok = len(rows)
        results_path = out / RESULTS

        def snapshot() -> None:
            pending = [_row(t, "pending") for t in tasks if t["case_id"] not in rows]
            write_results(results_path, list(rows.values()) + pending, exp.param_names)

        if progress:
            progress("start", {}, summary)
            for r in rows.values():
                progress("skip", r, summary)
        if not todo:
            snapshot()
            summary.rows = sorted(rows.values(), key=lambda r: r["case_id"])
            summary.elapsed_s = time.perf_counter() - t_start
            return summary
        stages = exp.campaign.stages
        backend = make_backend(workers, scheduler, threads)
        summary.backend, summary.workers = backend.name, backend.workers
        summary.worker_threads = backend.threads
        if isinstance(backend, DaskBackend):
            try:
                backend.check_shared_storage(out)
                if stages is None or "scan" in stages:
                    summary.worker_warmup_s = backend.warm_kernels()
            except BaseException:
                backend.close()
                raise
        events = open(out / "events.jsonl", "a")
        try:
            if prewarm and (stages is None or "target" in stages):
                targets = {}
                for t in todo:
                    from hdtsim.core.config import content_hash

                    targets.setdefault(content_hash(t["config"]["target"]), t["config"]["target"])
                for _i, _key, exc in backend.map_unordered(prewarm_target, list(targets.values())):
                    pass  # a target that fails to build fails its cases, with the traceback, below
            last_flush = time.perf_counter()
            for i, row, exc in backend.map_unordered(run_case, todo):
                task = todo[i]
                if exc is not None:  # the worker died (killed, out of memory): the case failed
                    row = _row(task, "failed", error=f"{type(exc).__name__}: {exc}",
                               traceback="".join(traceback.format_exception(exc)))
                rows[task["case_id"]] = row
                if row["status"] == "ok":
                    summary.n_ok += 1
                else:
                    summary.n_failed += 1
                events.write(json.dumps({"t": time.time(), "case_id": task["case_id"], "index": task["index"],
                                         "status": row["status"], "elapsed_s": row.get("elapsed_s"),
                                         "pid": row.get("pid"), "skipped": bool(row.get("skipped")),
                                         **{k: row.get(k) for k in _EVENT_STATS}}) + "\n")
                events.flush()
                if progress:
                    progress(row["status"], row, summary)
                if time.perf_counter() - last_flush >= flush_every_s:
                    snapshot()
                    last_flush = time.perf_counter()
        finally:
            events.close()
            backend.close()
        snapshot()
        summary.rows = sorted(rows.values(), key=lambda r: r["case_id"])
        summary.elapsed_s = time.perf_counter() - t_start
        return summary
    finally:
        lock.close()


def rebuild_results(out: Path | str) -> Path:
    """Rewrite DIR/results.parquet from campaign.json and the case directories."""
    out = Path(out)
    doc = json.loads((out / "campaign.json").read_text())
    rows = []
    for c in doc["cases"]:
        task = {**c, "case_dir": str(out / "cases" / c["case_id"])}
        r = done_row(task)
        if r is None:
            err = out / "cases" / c["case_id"] / "error.json"
            if err.exists():
                e = json.loads(err.read_text())
                r = _row(task, "failed", error=e.get("error"), traceback=e.get("traceback"))
            else:
                r = _row(task, "pending")
        rows.append(r)
    return write_results(out / RESULTS, rows, doc["params"])
