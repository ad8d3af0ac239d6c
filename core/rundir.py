"""The run directory: its paths, atomic writes, the manifest, and how a run is written.

RUN/
  manifest.json   written last: a run without one is incomplete
  truth/          what only the simulator knows
  sensors/        what a real test would have on disk afterwards
  products/       what the detection chain produces
  validation/     grading against truth

A command that writes a run does it in a staging directory beside it, `RUN.partial/` (`StagedRun`):
the staging directory is the run's lock (created exclusively, `flock`ed while the command runs,
released by the kernel when the process dies, so a stale one is taken over), it holds
`.hdtsim-partial.json` (pid, command, start) while the command works, and the finished directory,
manifest included, replaces RUN by one rename (an atomic exchange, `renameat2(RENAME_EXCHANGE)`,
when RUN already exists). RUN is therefore always either absent or complete; a killed command
leaves RUN as it was and a visibly incomplete `RUN.partial/`. Adding a stage to an existing run
starts the staging directory as a hard-link copy of it (every writer replaces files by rename, so
the original is never modified). See docs/api.md, "Run directory".
"""
from __future__ import annotations

import errno
import fnmatch
import hashlib
import json
import os
import platform
import shutil
import socket
import stat
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Optional

MANIFEST = "manifest.json"
MANIFEST_VERSION = 2
SUBDIRS = ("truth", "sensors", "products", "validation")
PARTIAL_SUFFIX = ".partial"
PARTIAL_MARKER = ".hdtsim-partial.json"

# Which stage writes which file (for messages; a manifest's `stage_io` outputs take precedence).
PRODUCERS: tuple[tuple[str, str], ...] = (
    ("truth/target.*", "target"), ("sensors/survey.csv", "target"),
    ("truth/trajectory.parquet", "simulate"), ("truth/sled.json", "simulate"), ("truth/alignment.json", "simulate"),
    ("sensors/imu.parquet", "simulate"), ("sensors/ldm.parquet", "simulate"), ("sensors/accel.parquet", "simulate"),
    ("sensors/timing.json", "simulate"), ("sensors/alignment.json", "simulate"),
    ("sensors/sled_survey.json", "simulate"),
    ("sensors/lidar*", "scan"), ("truth/lidar_*", "scan"),
    ("sensors/digicam/**", "digicam"), ("truth/digicam_*", "digicam"),
    ("products/**", "process"), ("validation/**", "validate"),
)


class RunDirError(ValueError):
    """A run directory that cannot be used as asked: damaged, stale, another configuration's, busy.
    The command line reports it as one `error:` line with exit status 2."""


class RunLocked(RunDirError):
    """Another live hdtsim command is writing the run directory."""


def match_path(rel: str, pattern: str) -> bool:
    """`rel` (a posix path relative to the run) matches `pattern`: `*` within one part, a final `**`
    any number of parts (`products/**`)."""
    parts, pats = rel.split("/"), pattern.split("/")
    if pats and pats[-1] == "**":
        head = pats[:-1]
        return len(parts) > len(head) and all(fnmatch.fnmatchcase(a, b) for a, b in zip(parts, head))
    return len(parts) == len(pats) and all(fnmatch.fnmatchcase(a, b) for a, b in zip(parts, pats))


def producer_of(rel: str, manifest: Mapping[str, Any] | None = None) -> str:
    """The stage that writes `rel`: the manifest's record of the stage outputs, else the design's table."""
    for stage, io in ((manifest or {}).get("stage_io") or {}).items():
        if isinstance(io, dict) and rel in (io.get("outputs") or ()):
            return stage
    for pattern, stage in PRODUCERS:
        if match_path(rel, pattern):
            return stage
    return "unknown"


@contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o644)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_bytes_atomic(path: Path | str, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text_atomic(path: Path | str, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays and paths for JSON (deterministic)."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json_atomic(path: Path | str, obj: Any) -> Path:
    text = json.dumps(to_jsonable(obj), indent=2, sort_keys=False, allow_nan=True) + "\n"
    return write_text_atomic(path, text)


def copy_atomic(src: Path | str, dst: Path | str) -> Path:
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)
    return Path(dst)


def sha256_file(path: Path | str, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def package_versions(names: tuple[str, ...] = (
    "hdtsim", "numpy", "scipy", "cadquery", "cadquery-ocp", "mitsuba", "drjit", "pydantic",
    "pyarrow", "opencv-python-headless", "trimesh",
)) -> dict[str, str]:
    out = {"python": platform.python_version()}
    for n in names:
        try:
            out[n] = metadata.version(n)
        except metadata.PackageNotFoundError:
            out[n] = "not installed"
    return out


# --------------------------------------------------------------------------------------- hashing, listing
_HASHES: dict[tuple[int, int, int, int], str] = {}  # (dev, inode, size, mtime_ns) -> sha256, this process


def _sha256_cached(path: Path, st: os.stat_result) -> str:
    key = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    h = _HASHES.get(key)
    if h is None:
        h = sha256_file(path)
        if len(_HASHES) > 200_000:
            _HASHES.clear()
        _HASHES[key] = h
    return h


def _walk_files(root: Path) -> Iterator[tuple[str, Path, os.stat_result]]:
    """Every regular file under root (a symbolic link to a regular file counts; linked directories are
    not entered, so a link loop ends), sorted, with its relative posix path and stat. Names that start
    with '.' are left out (temporary files of atomic writes, locks, markers)."""
    def walk(folder: Path, rel: str) -> Iterator[tuple[str, Path, os.stat_result]]:
        try:
            with os.scandir(folder) as it:
                entries = sorted(it, key=lambda e: e.name)
        except (FileNotFoundError, NotADirectoryError):
            return
        except OSError as exc:
            raise RunDirError(f"{folder}: cannot list ({exc.strerror or exc})") from None
        for e in entries:
            if e.name.startswith("."):
                continue
            r = f"{rel}{e.name}"
            try:
                if e.is_dir(follow_symlinks=False):
                    yield from walk(Path(e.path), r + "/")
                    continue
                st = os.stat(e.path)  # follows a link; a loop or a dangling link raises
            except OSError:
                continue
            if stat.S_ISREG(st.st_mode):
                yield r, Path(e.path), st
    yield from walk(Path(root), "")


def _hash_files(root: Path, keep: Callable[[str], bool] = lambda rel: True) -> dict[str, str]:
    out: dict[str, str] = {}
    for rel, path, st in _walk_files(root):
        if rel == MANIFEST or not keep(rel):
            continue
        try:
            out[rel] = _sha256_cached(path, st)
        except OSError as exc:
            raise RunDirError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return out


# --------------------------------------------------------------------------------------- the manifest
def manifest_problem(doc: Any) -> str | None:
    """Why `doc` is not a run manifest (None when it is one): the types every reader relies on."""
    if not isinstance(doc, dict):
        return f"a JSON {type(doc).__name__ if doc is not None else 'null'} where an object is expected"
    need: dict[str, tuple[type, ...]] = {"seed": (int,), "stages": (list,), "config": (dict,), "files": (dict,)}
    optional: dict[str, tuple[type, ...]] = {"timings_s": (dict,), "extra": (dict,), "versions": (dict,),
                                             "stage_io": (dict,), "hdtsim_manifest_version": (int,)}
    for key, types in {**need, **optional}.items():
        if key not in doc:
            if key in need:
                return f"no {key!r}"
            continue
        v = doc[key]
        if not isinstance(v, types) or isinstance(v, bool):
            return f"{key!r} is a {type(v).__name__}, not a {types[0].__name__}"
    if not all(isinstance(s, str) for s in doc["stages"]):
        return "'stages' holds something other than stage names"
    if not all(isinstance(k, str) and isinstance(v, str) for k, v in doc["files"].items()):
        return "'files' is not a table of path -> sha256"
    for k, v in (doc.get("timings_s") or {}).items():
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            return f"timings_s[{k!r}] is a {type(v).__name__}, not a number"
    for stage, io in (doc.get("stage_io") or {}).items():
        if not isinstance(io, dict) or not isinstance(io.get("inputs", {}), dict) \
                or not isinstance(io.get("outputs", []), list):
            return f"stage_io[{stage!r}] is not {{inputs: {{path: sha256}}, outputs: [path]}}"
    return None


def read_manifest_file(path: Path) -> dict[str, Any]:
    """A manifest.json, checked (RunDirError naming the file and the reason otherwise)."""
    hint = ("manifest.json is written last by every hdtsim command that completes a run: redo the run "
            "(--overwrite), or remove manifest.json to process the recordings as they are")
    try:
        doc = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise RunDirError(f"{path}: cannot read the manifest ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise RunDirError(f"{path}: not a JSON manifest ({str(exc).splitlines()[0][:120]}); {hint}") from None
    except RecursionError:
        raise RunDirError(f"{path}: nested too deeply to be a manifest; {hint}") from None
    why = manifest_problem(doc)
    if why:
        raise RunDirError(f"{path}: not a run manifest ({why}); {hint}")
    return doc


# --------------------------------------------------------------------------------------- RunDir
@dataclass(frozen=True)
class RunDir:
    """A run directory's paths. `final` is where a staging directory (see StagedRun) will live once its
    command completes; paths recorded in products name that place (`public`)."""

    root: Path
    final: Optional[Path] = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))
        if self.final is not None:
            object.__setattr__(self, "final", Path(self.final))

    @property
    def truth(self) -> Path:
        return self.root / "truth"

    @property
    def sensors(self) -> Path:
        return self.root / "sensors"

    @property
    def products(self) -> Path:
        return self.root / "products"

    @property
    def validation(self) -> Path:
        return self.root / "validation"

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    def public(self, path: Path | str) -> Path:
        """`path` inside this directory as it will be named once the run is in place."""
        path = Path(path)
        if self.final is None:
            return path
        try:
            return self.final / path.relative_to(self.root)
        except ValueError:
            return path

    def create(self) -> "RunDir":
        for sub in SUBDIRS:
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        return self

    def is_staging(self) -> bool:
        return self.root.name.endswith(PARTIAL_SUFFIX) or (self.root / PARTIAL_MARKER).exists()

    def is_complete(self) -> bool:
        """manifest.json present (written last) and not a staging directory of an unfinished command."""
        return self.manifest_path.is_file() and not self.is_staging()

    def read_manifest(self) -> dict[str, Any]:
        """The checked manifest ({} when there is none); RunDirError when it is damaged."""
        if not self.manifest_path.exists() and not self.manifest_path.is_symlink():
            return {}
        return read_manifest_file(self.manifest_path)

    def file_hashes(self, keep: Callable[[str], bool] = lambda rel: True) -> dict[str, str]:
        """sha256 of every file (manifest and dot-files aside), by relative path."""
        return _hash_files(self.root, keep)

    def hashes_matching(self, patterns: Iterable[str]) -> dict[str, str]:
        pats = tuple(patterns)
        return self.file_hashes(lambda rel: any(match_path(rel, p) for p in pats))

    def write_manifest(self, *, config: dict[str, Any], seed: int, stage: str,
                       timings_s: dict[str, float], extra: dict[str, Any] | None = None,
                       previous: dict[str, Any] | None = None, stage_io: dict[str, Any] | None = None,
                       dropped: Iterable[str] = ()) -> Path:
        """Write manifest.json last, merging the stages recorded by earlier commands (`previous`, by
        default this directory's own manifest). `stage_io`: stage -> {inputs: {path: sha256},
        outputs: [path]} of the stages this command ran; `dropped`: stages whose products were removed
        because their inputs changed (their records go)."""
        previous = self.read_manifest() if previous is None else previous
        gone = set(dropped)
        stages = [s for s in previous.get("stages", []) if s not in gone]
        if stage not in stages:
            stages.append(stage)
        timings = {k: v for k, v in (previous.get("timings_s") or {}).items() if k.split(".")[0] not in gone}
        timings.update(timings_s)
        merged_extra = dict(previous.get("extra") or {})
        merged_extra.update(extra or {})
        io = {k: v for k, v in (previous.get("stage_io") or {}).items() if k not in gone}
        io.update(stage_io or {})
        manifest = {
            "hdtsim_manifest_version": MANIFEST_VERSION,
            "seed": int(seed),
            "stages": stages,
            "config": config,
            "versions": package_versions(),
            "timings_s": timings,
            "extra": merged_extra,
            "stage_io": io,
            "files": self.file_hashes(),
        }
        return write_json_atomic(self.manifest_path, manifest)


# --------------------------------------------------------------------------------------- checks on inputs
def check_recorded(run: RunDir, manifest: Mapping[str, Any], patterns: Iterable[str], stage: str,
                   missing_ok: bool = True) -> list[str]:
    """Check that the files of `run` matching `patterns` that the manifest records are the files it
    records (same sha256): a file changed since its producer wrote it is refused (RunDirError naming
    the file and the stage that writes it). Returns the recorded files that are missing (refused too
    unless missing_ok)."""
    pats = tuple(patterns)
    files = manifest.get("files") or {}
    recorded = {rel: h for rel, h in files.items() if any(match_path(rel, p) for p in pats)}
    if not recorded:
        return []
    present = run.hashes_matching(pats)
    missing = sorted(rel for rel in recorded if rel not in present)
    for rel in sorted(recorded):
        if rel in present and present[rel] != recorded[rel]:
            raise RunDirError(f"{run.root / rel}: changed since stage {producer_of(rel, manifest)} wrote it (its "
                              f"sha256 is not the one manifest.json records): {stage} refuses it; rerun "
                              f"that stage into the run, or redo the run with --overwrite")
    if missing and not missing_ok:
        rel = missing[0]
        raise RunDirError(f"{run.root / rel}: missing (written by stage {producer_of(rel, manifest)}; manifest.json "
                          f"records it): {stage} refuses an incomplete run; rerun that stage into the run")
    return missing


def stale_records(stage_io: Mapping[str, Any], current: Mapping[str, str], skip: Iterable[str] = ()) -> dict[str, str]:
    """The recorded stages whose inputs are no longer the files in the run, with the reason. A record
    with `scope` (patterns) was made from exactly the files matching it; one without, from the files
    it lists."""
    out: dict[str, str] = {}
    skipped = set(skip)
    for stage, io in stage_io.items():
        if stage in skipped or not isinstance(io, dict):
            continue
        inputs = io.get("inputs") or {}
        scope = io.get("scope")
        why = None
        for rel, h in sorted(inputs.items()):
            if rel not in current:
                why = f"its input {rel} (written by stage {producer_of(rel, {'stage_io': stage_io})}) is gone"
            elif current[rel] != h:
                why = f"its input {rel} (written by stage {producer_of(rel, {'stage_io': stage_io})}) has changed"
            if why:
                break
        if why is None and scope:
            new = sorted(rel for rel in current if rel not in inputs and any(match_path(rel, p) for p in scope))
            if new:
                why = f"{new[0]} (written by stage {producer_of(new[0], {'stage_io': stage_io})}) was not there when it ran"
        if why:
            out[stage] = why
    return out


# --------------------------------------------------------------------------------------- staging + lock
def staging_path(root: Path | str) -> Path:
    root = Path(root)
    return root.with_name(root.name + PARTIAL_SUFFIX)


def read_partial_marker(folder: Path) -> dict[str, Any]:
    try:
        doc = json.loads((Path(folder) / PARTIAL_MARKER).read_text())
        return doc if isinstance(doc, dict) else {}
    except (OSError, ValueError, UnicodeDecodeError):
        return {}


def _describe(info: Mapping[str, Any]) -> str:
    parts = []
    if info.get("pid") is not None:
        parts.append(f"pid {info['pid']}")
    if info.get("command"):
        parts.append(f"`{info['command']}`")
    if info.get("started"):
        parts.append(f"since {info['started']}")
    return ", ".join(parts) or "unknown process"


def _chmod_writable(path: str) -> None:
    try:
        os.chmod(path, stat.S_IMODE(os.lstat(path).st_mode) | stat.S_IWUSR | stat.S_IXUSR | stat.S_IRUSR)
    except OSError:
        pass


def _rmtree(path: Path) -> None:
    """Remove a tree we own, read-only folders included; what cannot be removed is left (never raises)."""
    def onerror(fn, p, exc_info):
        parent = os.path.dirname(p)
        _chmod_writable(parent)
        _chmod_writable(p)
        try:
            if os.path.isdir(p) and not os.path.islink(p):
                shutil.rmtree(p, ignore_errors=True)
            else:
                os.unlink(p)
        except OSError:
            pass

    if os.path.lexists(path):
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path, onerror=onerror)
        else:
            try:
                os.unlink(path)
            except OSError:
                pass


def _empty_dir(path: Path) -> None:
    with os.scandir(path) as it:
        names = [e.name for e in it]
    for n in names:
        _rmtree(path / n)


def _lock_staging(staging: Path) -> tuple[int, dict[str, Any] | None]:
    """Create (or take over) the staging directory and flock it. Returns the locked descriptor and,
    when a stale staging directory of a dead command was taken over, what its marker said."""
    import fcntl

    for _ in range(5):
        created = False
        try:
            os.mkdir(staging)
            created = True
        except FileExistsError:
            pass
        except OSError as exc:
            raise RunDirError(f"{staging}: cannot create the staging directory ({exc.strerror or exc}); "
                              "hdtsim writes a run beside it and renames it into place, so the folder that "
                              "holds the run must be writable") from None
        try:
            fd = os.open(staging, os.O_RDONLY | os.O_DIRECTORY)
        except FileNotFoundError:
            continue
        except NotADirectoryError:
            raise RunDirError(f"{staging}: exists and is not a directory (hdtsim stages the run there): "
                              "remove it") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise RunDirError(f"{staging}: cannot lock ({exc.strerror or exc})") from None
            info = read_partial_marker(staging)
            raise RunLocked(f"{staging.with_name(staging.name[:-len(PARTIAL_SUFFIX)])}: another hdtsim command "
                            f"({_describe(info)}) is writing this run directory (staging {staging.name}); "
                            "wait for it to finish, or write elsewhere") from None
        try:
            same = os.stat(staging, follow_symlinks=False)
            mine = os.fstat(fd)
        except FileNotFoundError:
            os.close(fd)
            continue
        if (same.st_dev, same.st_ino) != (mine.st_dev, mine.st_ino):
            os.close(fd)
            continue
        took_over = None
        if not created:
            took_over = read_partial_marker(staging) or {"pid": None}
            try:
                _empty_dir(staging)
            except OSError as exc:
                os.close(fd)
                raise RunDirError(f"{staging}: cannot clear the stale staging directory ({exc.strerror or exc})") from None
        return fd, took_over
    raise RunLocked(f"{staging}: could not lock the staging directory (another command keeps replacing it)")


def _renameat2_exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    if fn(AT_FDCWD, os.fsencode(str(a)), AT_FDCWD, os.fsencode(str(b)), RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _clone_tree(src: Path, dst: Path, drop: Callable[[str], bool]) -> None:
    """Fill `dst` with `src`'s tree: hard links to its files (a copy where a link cannot be made),
    symbolic links as links (never followed), folders as folders; the manifest, markers, temporary
    files of atomic writes and the paths `drop` selects are left out."""
    def walk(s: Path, d: Path, rel: str) -> None:
        try:
            with os.scandir(s) as it:
                entries = sorted(it, key=lambda e: e.name)
        except OSError as exc:
            raise RunDirError(f"{s}: cannot list ({exc.strerror or exc})") from None
        for e in entries:
            r = f"{rel}{e.name}"
            if (not rel and e.name in (MANIFEST, PARTIAL_MARKER)) or (e.name.startswith(".") and e.name.endswith(".tmp")) \
                    or drop(r):
                continue
            target = d / e.name
            try:
                if e.is_symlink():
                    os.symlink(os.readlink(e.path), target)
                elif e.is_dir(follow_symlinks=False):
                    os.mkdir(target)
                    walk(Path(e.path), target, r + "/")
                    shutil.copymode(e.path, target)
                elif e.is_file(follow_symlinks=False):
                    try:
                        os.link(e.path, target, follow_symlinks=False)
                    except OSError:
                        shutil.copy2(e.path, target, follow_symlinks=False)
                # sockets, fifos, devices are not part of a run: left out
            except RunDirError:
                raise
            except OSError as exc:
                raise RunDirError(f"{e.path}: cannot copy into the staging directory ({exc.strerror or exc})") from None
    walk(Path(src), Path(dst), "")


class StagedRun:
    """Write (or add to) the run directory `root` through its staging directory `root.partial`:

        with StagedRun(out, command="hdtsim scan ...", clone=True, drop=lambda rel: ...) as st:
            ... write into st.run (a RunDir whose `final` is out) ...
            st.run.write_manifest(...)
            st.commit()          # one rename: out becomes the staging directory's tree

    Leaving the block without commit() (an exception) removes the staging directory and leaves `out`
    as it was. `clone`: start from a hard-link copy of `out` (less the paths `drop` selects).
    `took_over`: the marker of a dead command's staging directory that was reused (else None)."""

    def __init__(self, root: Path | str, *, command: str = "", clone: bool = False,
                 drop: Callable[[str], bool] = lambda rel: False):
        final = Path(root).absolute()
        if final.is_symlink():
            final = final.resolve()
        self.final = final
        self.staging = staging_path(final)
        self.command = command
        self.clone = clone
        self.drop = drop
        self.committed = False
        self.took_over: dict[str, Any] | None = None
        self._fd: int | None = None
        self.run: RunDir = RunDir(self.staging, final=self.final)

    def __enter__(self) -> "StagedRun":
        if self.final.name.endswith(PARTIAL_SUFFIX):
            raise RunDirError(f"{self.final}: names ending in {PARTIAL_SUFFIX} are hdtsim's staging directories; "
                              "choose another run directory")
        if self.final.exists() and not self.final.is_dir():
            raise RunDirError(f"{self.final}: exists and is not a directory")
        try:
            self.final.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunDirError(f"{self.final.parent}: cannot create ({exc.strerror or exc})") from None
        self._fd, self.took_over = _lock_staging(self.staging)
        try:
            write_json_atomic(self.staging / PARTIAL_MARKER, {
                "pid": os.getpid(), "host": socket.gethostname(), "command": self.command,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "final": str(self.final),
                "note": "an hdtsim command is writing this run; if it is not running any more, this "
                        "directory is an incomplete run and the next command into the run removes it"})
            if self.clone and self.final.is_dir():
                _clone_tree(self.final, self.staging, self.drop)
        except BaseException:
            self._release(remove=True)
            raise
        return self

    def commit(self) -> Path:
        """Put the staging directory in place of the run directory (one rename / atomic exchange)."""
        staging, final = self.staging, self.final
        try:
            (staging / PARTIAL_MARKER).unlink()
        except FileNotFoundError:
            pass
        if final.is_dir():
            shutil.copymode(final, staging)
        if not os.path.lexists(final):
            try:
                os.rename(staging, final)
            except OSError as exc:
                raise RunDirError(f"{final}: cannot put the run in place ({exc.strerror or exc}); "
                                  f"the finished run is in {staging}") from None
            self.committed = True
            return final
        import fcntl

        old_fd = os.open(final, os.O_RDONLY | os.O_DIRECTORY)
        try:
            try:  # the old tree, once swapped to the staging path, stays ours until it is removed
                fcntl.flock(old_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                pass
            if _renameat2_exchange(staging, final):
                self.committed = True
                _rmtree(staging)
            else:  # no atomic exchange here: two renames, the old tree kept aside until the new is in place
                aside = final.with_name(f".{final.name}.old-{os.getpid()}")
                os.rename(final, aside)
                os.rename(staging, final)
                self.committed = True
                _rmtree(aside)
        finally:
            os.close(old_fd)
        return final

    def _release(self, remove: bool) -> None:
        if self._fd is None:
            return
        try:
            if remove and os.path.isdir(self.staging):
                _rmtree(self.staging)
        finally:
            os.close(self._fd)
            self._fd = None

    def __exit__(self, exc_type, exc, tb) -> bool:
        self._release(remove=not self.committed)
        return False
