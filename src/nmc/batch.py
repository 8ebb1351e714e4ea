"""Compress many meshes into a folder of ``.nmc`` files (batch front end of paper §3.2).

Each input goes through the same path as ``nmc compress`` — :func:`nmc.mesh.io.load_mesh`, then
:func:`nmc.rate.compress` — and its file is written to ``<output_dir>/<stem>.nmc``. A batch:

* takes a folder (every mesh file in it, sorted by name), a glob pattern, or a list of paths;
* refuses two inputs with the same stem (they would write the same output);
* records in ``<output_dir>/nmc-batch.json`` (:data:`MANIFEST`), for every file it wrote, the
  settings it was made with (:func:`batch_settings`), the SHA-256 of its input and of the file;
* is resumable: an input whose output is recorded with the same settings and input, is unchanged
  and has a valid ``.nmc`` preamble, header and section table (:func:`nmc.bitstream.read_header`)
  is skipped; a recorded output made with other settings or from another input, or corrupt, is
  redone. An existing output that the manifest does not record is only replaced with
  ``force=True``. Outputs are written to a temporary file in the output folder and then named:
  a new output exclusively (if another process created it meanwhile, the file fails and the
  other file stays), a redone one by a rename, so an interrupted batch never leaves a partial
  ``.nmc`` under the final name;
* runs the files in-process (``workers=1``), in a :class:`~concurrent.futures.ProcessPoolExecutor`
  (``workers > 1``) or through ``dask.delayed`` with the multiprocessing scheduler
  (``executor="dask"``, optional dependency);
* prints one line per file as it finishes and a summary table at the end. A file that fails is
  recorded (its :class:`~nmc.errors.NMCError` message, or ``internal error: ...`` for anything
  else) and the batch goes on.

Worker processes are started with ``spawn`` and limit their math libraries to
``cpu_count // workers`` threads each (unless the environment already sets
``OMP_NUM_THREADS`` / ``NUMBA_NUM_THREADS``), so that N workers do not oversubscribe the CPU.
Because of ``spawn``, a script that calls :func:`compress_batch` with ``workers > 1`` or
``executor="dask"`` must guard its entry point with ``if __name__ == "__main__":``.
"""

from __future__ import annotations

import glob
import hashlib
import json
import multiprocessing
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from nmc.errors import (
    ConfigError,
    MissingDependencyError,
    NMCError,
    OutputError,
    OutputExistsError,
)

if TYPE_CHECKING:  # the heavy modules are imported in the workers, after the thread limits
    from nmc.rate import CompressConfig

__all__ = [
    "EXECUTORS",
    "MANIFEST",
    "MESH_SUFFIXES",
    "BatchResult",
    "batch_settings",
    "collect_inputs",
    "compress_batch",
    "format_summary",
    "output_is_valid",
    "plan_outputs",
    "read_manifest",
]

#: The file in the output folder that records how each output was made.
MANIFEST = "nmc-batch.json"
#: CompressConfig fields that do not change the file (left out of :func:`batch_settings`).
_NOT_SETTINGS = ("progress", "threads")

#: Executors accepted by :func:`compress_batch`.
EXECUTORS = ("local", "dask")

#: File suffixes a folder input is scanned for (those :func:`nmc.mesh.io.load_mesh` reads).
MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf", ".drc")

_GLOB_CHARS = frozenset("*?[")
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                "NUMBA_NUM_THREADS")


@dataclass
class BatchResult:
    """What happened to one input of a batch.

    Attributes
    ----------
    input : Path
        The mesh file.
    output : Path
        ``<output_dir>/<stem>.nmc``.
    status : str
        ``"ok"`` (compressed now), ``"skipped"`` (a valid output made with the same settings
        from the same input already existed) or ``"failed"``.
    n_bytes : int or None
        Size of the output file (``ok`` and ``skipped``).
    codec : str or None
        Codec recorded in the output file (``ok`` and ``skipped``).
    seconds : float
        Wall-clock time spent on this file (loading, compressing, writing); 0 when skipped.
    error : str or None
        The failure message (``failed``): an :class:`~nmc.errors.NMCError` message, or
        ``"internal error: <type>: <message>"`` for any other exception.
    redone : str or None
        Why an existing output was compressed again (``ok`` only), e.g. ``"settings changed:
        size 8000 -> 16000"``.
    """

    input: Path
    output: Path
    status: str
    n_bytes: int | None = None
    codec: str | None = None
    seconds: float = 0.0
    error: str | None = None
    redone: str | None = None

    @property
    def ok(self) -> bool:
        """True unless the file failed."""
        return self.status != "failed"

    def to_dict(self) -> dict[str, Any]:
        """JSON-serializable form (paths as strings)."""
        d = asdict(self)
        d["input"], d["output"] = str(self.input), str(self.output)
        return d


# --- inputs and outputs -----------------------------------------------------------------------


def _is_glob(text: str) -> bool:
    return any(c in _GLOB_CHARS for c in text)


def collect_inputs(inputs: str | os.PathLike | Iterable[str | os.PathLike]) -> list[Path]:
    """The mesh files a batch works on.

    Parameters
    ----------
    inputs : str, path-like or list of them
        A folder (its mesh files, by :data:`MESH_SUFFIXES`, not recursive, sorted by name), a
        glob pattern (``"meshes/*.obj"``, ``"**"`` recursive; matching files, sorted), one mesh
        file, or a list of paths (kept in the given order; a missing one fails in the batch).

    Returns
    -------
    list of Path

    Raises
    ------
    ConfigError
        A single folder, pattern or path that gives no file.
    """
    if isinstance(inputs, (str, os.PathLike)):
        text = os.fspath(inputs)
        p = Path(text)
        if p.is_dir():
            files = sorted(q for q in p.iterdir()
                           if q.is_file() and q.suffix.lower() in MESH_SUFFIXES
                           and not q.name.startswith("."))
            if not files:
                raise ConfigError(
                    f"{p}: the folder holds no mesh file ({', '.join(MESH_SUFFIXES)})"
                )
            return files
        if _is_glob(text):
            files = sorted(Path(q) for q in glob.glob(text, recursive=True) if Path(q).is_file())
            if not files:
                raise ConfigError(f"the pattern {text!r} matches no file")
            return files
        if not p.exists():
            raise ConfigError(f"{p}: no such file, folder or pattern; check the path")
        return [p]
    files = [Path(os.fspath(q)) for q in inputs]
    if not files:
        raise ConfigError("the list of inputs is empty; give at least one mesh file")
    return files


def plan_outputs(files: Sequence[Path], output_dir: str | os.PathLike) -> list[Path]:
    """``<output_dir>/<stem>.nmc`` for every input.

    Raises
    ------
    ConfigError
        Two inputs share a stem (e.g. ``a.obj`` and ``b/a.ply``): they would write one file.
    """
    out_dir = Path(output_dir)
    by_stem: dict[str, list[Path]] = {}
    for f in files:
        by_stem.setdefault(f.stem, []).append(f)
    dups = {s: fs for s, fs in by_stem.items() if len(fs) > 1}
    if dups:
        lines = "; ".join(f"{s}.nmc <- " + ", ".join(map(str, fs))
                          for s, fs in sorted(dups.items()))
        raise ConfigError(
            f"{sum(len(v) for v in dups.values())} inputs share a file stem and would write the "
            f"same output ({lines}); rename them or compress them in separate batches"
        )
    return [out_dir / f"{f.stem}.nmc" for f in files]


def output_is_valid(path: Path) -> tuple[int, str] | None:
    """``(bytes, codec)`` of an existing output that reads as ``.nmc``, else None.

    The preamble, header (with its CRC32) and section table are checked, and the sections must
    end exactly at the end of the file, so a truncated or partly written file is not valid.
    Section payload CRCs are not checked (that would need a full read; use ``nmc info``).
    """
    from nmc.bitstream import read_header
    from nmc.bitstream.ids import CodecKind

    try:
        data = path.read_bytes()
    except OSError:
        return None
    try:
        ci = read_header(data)
    except NMCError:
        return None
    names = {CodecKind.NEURAL_FIELD: "neural", CodecKind.WAVELET: "wavelet",
             CodecKind.DRACO: "draco"}
    return len(data), names.get(ci.header.codec, str(ci.header.codec))


def batch_settings(cfg: CompressConfig) -> dict[str, Any]:
    """The settings recorded for an output: every CompressConfig field that changes the file."""
    return {f.name: getattr(cfg, f.name) for f in fields(cfg) if f.name not in _NOT_SETTINGS}


def _sha256(path: Path) -> str | None:
    h = hashlib.sha256()
    try:
        with path.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except OSError:
        return None
    return h.hexdigest()


def read_manifest(output_dir: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """The manifest's records, by output file name (empty if there is none or it is unreadable).

    Each record holds ``input``, ``input_sha256``, ``settings`` (:func:`batch_settings`),
    ``output_sha256``, ``bytes`` and ``codec``.
    """
    try:
        d = json.loads((Path(output_dir) / MANIFEST).read_text())
        files = dict(d["files"])
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return {k: v for k, v in files.items() if isinstance(v, dict)}


def _write_manifest(out_dir: Path, records: dict[str, dict[str, Any]]) -> None:
    body = json.dumps({"format": 1, "files": dict(sorted(records.items()))}, indent=1)
    _write_atomic(out_dir / MANIFEST, body.encode() + b"\n", replace_existing=True)


def _settings_change(old: dict[str, Any], new: dict[str, Any]) -> str | None:
    """``"size 8000 -> 16000, codec draco -> wavelet"``, or None if they are the same."""
    diff = [f"{k} {old.get(k)} -> {new[k]}" for k in new if old.get(k, None) != new[k]]
    return ", ".join(diff) or None


def _write_atomic(path: Path, data: bytes, replace_existing: bool) -> None:
    """Write through a temporary file; a new name exclusively (FileExistsError if taken)."""
    from nmc.cli_files import link_exclusive, new_file_mode

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, new_file_mode())
        if replace_existing:
            os.replace(tmp, path)
        else:
            link_exclusive(Path(tmp), path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


# --- one file ---------------------------------------------------------------------------------


def _compress_one(src: Path, out: Path, cfg: CompressConfig,
                  replace_existing: bool = False) -> BatchResult:
    """Load, compress and write one file; never raises for a per-file problem."""
    t0 = time.perf_counter()
    try:
        from nmc.mesh.io import load_mesh
        from nmc.rate import compress

        mesh = load_mesh(src)
        enc = compress(mesh, cfg)
        try:
            _write_atomic(out, enc.data, replace_existing)
        except FileExistsError:
            raise OutputExistsError(f"{out} was created by another process while this batch "
                                    "ran; it was left as it is") from None
        except OSError as e:
            raise OutputError(f"cannot write {out}: {e.strerror or e}") from None
        return BatchResult(src, out, "ok", enc.n_bytes, enc.codec, time.perf_counter() - t0)
    except NMCError as e:
        return BatchResult(src, out, "failed", seconds=time.perf_counter() - t0,
                           error=str(e) or type(e).__name__)
    except Exception as e:  # noqa: BLE001 - one bad file must not stop the batch
        return BatchResult(src, out, "failed", seconds=time.perf_counter() - t0,
                           error=f"internal error: {type(e).__name__}: {e}")


def _init_worker(threads: int) -> None:
    """Worker start-up: cap the math libraries' threads before they are imported."""
    for var in _THREAD_VARS:
        os.environ.setdefault(var, str(threads))


def _threads_per_worker(workers: int) -> int:
    return max(1, (os.cpu_count() or 1) // workers)


def _pool(workers: int):
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker,
                               initargs=(_threads_per_worker(workers),))


# --- executors --------------------------------------------------------------------------------


def _run_local(jobs: list[tuple[int, Path, Path, bool]], cfg, workers: int,
               done: Callable[[int, BatchResult], None]) -> None:
    if workers == 1:
        for i, src, out, rep in jobs:
            done(i, _compress_one(src, out, cfg, rep))
        return
    from concurrent.futures import as_completed

    with _pool(workers) as pool:
        futures = {pool.submit(_compress_one, src, out, cfg, rep): (i, src, out)
                   for i, src, out, rep in jobs}
        for fut in as_completed(futures):
            i, src, out = futures[fut]
            try:
                res = fut.result()
            except Exception as e:  # noqa: BLE001 - a worker died (BrokenProcessPool, pickling)
                res = BatchResult(src, out, "failed",
                                  error=f"internal error: {type(e).__name__}: {e}")
            done(i, res)


def _import_dask():
    try:
        import dask
        from dask.callbacks import Callback
    except ImportError as e:
        raise MissingDependencyError(
            f"executor='dask' needs dask ({e}); install it with: pip install 'nmc[cluster]'"
        ) from None
    return dask, Callback


def _run_dask(jobs: list[tuple[int, Path, Path, bool]], cfg, workers: int,
              done: Callable[[int, BatchResult], None]) -> None:
    dask, Callback = _import_dask()
    keys = {f"nmc-batch-{i}": (i, src, out, rep) for i, src, out, rep in jobs}
    tasks = [dask.delayed(_compress_one, pure=False)(src, out, cfg, rep, dask_key_name=k)
             for k, (_, src, out, rep) in keys.items()]
    reported: set[int] = set()

    def posttask(key, result, dsk, state, worker_id):  # noqa: ARG001 - dask's signature
        if key in keys and isinstance(result, BatchResult):
            i = keys[key][0]
            reported.add(i)
            done(i, result)

    try:
        with _pool(workers) as pool, Callback(posttask=posttask):
            dask.compute(*tasks, scheduler="processes", pool=pool, chunksize=1,
                         optimize_graph=False)
    except Exception as e:  # noqa: BLE001 - scheduler failure: record what did not finish
        for i, src, out, _ in jobs:
            if i not in reported:
                done(i, BatchResult(src, out, "failed",
                                    error=f"internal error: {type(e).__name__}: {e}"))


# --- report -----------------------------------------------------------------------------------


def _fmt_bytes(n: int | None) -> str:
    from nmc.units import format_size

    return "-" if n is None else format_size(n)


def _progress_line(k: int, n: int, r: BatchResult) -> str:
    head = f"[{k}/{n}] {r.input.name}"
    if r.status == "ok":
        again = f" (redone: {r.redone})" if r.redone else ""
        return (f"{head}: {_fmt_bytes(r.n_bytes)} ({r.n_bytes} bytes), {r.codec}, "
                f"{r.seconds:.1f} s{again}")
    if r.status == "skipped":
        return (f"{head}: skipped, {r.output.name} was made with the same settings "
                f"({r.n_bytes} bytes, {r.codec})")
    return f"{head}: FAILED: {r.error}"


def format_summary(results: Sequence[BatchResult], wall_seconds: float | None = None) -> str:
    """The end-of-batch table (file, status, bytes, codec, seconds) and totals."""
    rows = [("file", "status", "bytes", "codec", "seconds")]
    for r in results:
        rows.append((r.input.name, r.status, "-" if r.n_bytes is None else str(r.n_bytes),
                     r.codec or "-", f"{r.seconds:.1f}"))
    widths = [max(len(row[c]) for row in rows) for c in range(5)]
    right = (False, False, True, False, True)

    def fmt(row):
        return "  ".join(s.rjust(w) if rj else s.ljust(w)
                         for s, w, rj in zip(row, widths, right, strict=True)).rstrip()

    lines = [fmt(rows[0]), "  ".join("-" * w for w in widths)]
    lines += [fmt(row) for row in rows[1:]]
    count = {s: sum(r.status == s for r in results) for s in ("ok", "skipped", "failed")}
    total_bytes = sum(r.n_bytes or 0 for r in results if r.ok)
    total_s = sum(r.seconds for r in results)
    tail = (f"{len(results)} files: {count['ok']} compressed, {count['skipped']} skipped, "
            f"{count['failed']} failed; {_fmt_bytes(total_bytes)} ({total_bytes} bytes) in "
            f"outputs; {total_s:.1f} s of compression")
    if wall_seconds is not None:
        tail += f", {wall_seconds:.1f} s wall-clock"
    lines.append(tail)
    failed = [r for r in results if r.status == "failed"]
    if failed:
        lines.append("failures:")
        lines += [f"  {r.error}" if str(r.input) in (r.error or "") else f"  {r.input}: {r.error}"
                  for r in failed]
    return "\n".join(lines) + "\n"


# --- entry point ------------------------------------------------------------------------------


def _plan(src: Path, out: Path, record: dict[str, Any] | None, settings: dict[str, Any],
          input_sha: str | None, resume: bool, force: bool) -> tuple[str, str | None]:
    """What to do with one input: ``("new" | "redo" | "skip" | "refuse", reason)``."""
    if not out.exists() and not out.is_symlink():
        return "new", None
    if not out.is_file():
        return "refuse", f"{out} exists and is not a regular file; move it away"
    if record is None:
        if force:
            return "redo", "replaced (--force)"
        return "refuse", (f"{out} exists and {out.parent / MANIFEST} does not record it (not "
                          "made by nmc compress-batch here); pass --force to replace it or "
                          "choose another output folder")
    if not resume:
        return "redo", "--no-resume"
    change = _settings_change(record.get("settings") or {}, settings)
    if change:
        return "redo", f"settings changed: {change}"
    if input_sha is None or record.get("input_sha256") != input_sha:
        return "redo", f"input {src.name} changed"
    if output_is_valid(out) is None or _sha256(out) != record.get("output_sha256"):
        return "redo", f"{out.name} is damaged"
    return "skip", None


def compress_batch(inputs: str | os.PathLike | Iterable[str | os.PathLike],
                   output_dir: str | os.PathLike, cfg: CompressConfig, *, workers: int = 1,
                   executor: str = "local", resume: bool = True, force: bool = False,
                   stream: TextIO | None = sys.stdout) -> list[BatchResult]:
    """Compress every input mesh to ``<output_dir>/<stem>.nmc``.

    Parameters
    ----------
    inputs : str, path-like or list of them
        See :func:`collect_inputs`.
    output_dir : path-like
        Created (with parents) if missing.
    cfg : CompressConfig
        Used for every file. Its per-file progress bars are turned off (the batch prints one
        line per file instead).
    workers : int
        Processes working at once; 1 runs everything in this process (local executor).
    executor : {"local", "dask"}
        ``"dask"`` builds one ``dask.delayed`` task per file and computes them with the
        multiprocessing scheduler on ``workers`` processes (needs ``pip install 'nmc[cluster]'``).
    resume : bool
        Skip inputs whose output the manifest records with the same settings and input and that
        is unchanged and valid (see :func:`output_is_valid`); False recompresses every output.
    force : bool
        Also replace existing outputs that the manifest does not record (otherwise such a file
        fails and is left as it is).
    stream : text stream or None
        Where progress lines and the summary go (None: silent).

    Returns
    -------
    list of BatchResult
        One per input, in input order.

    Raises
    ------
    ConfigError
        No inputs, duplicate stems, ``workers < 1`` or an unknown executor.
    MissingDependencyError
        ``executor="dask"`` without dask installed.
    """
    if executor not in EXECUTORS:
        raise ConfigError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    if executor == "dask":
        _import_dask()
    files = collect_inputs(inputs)
    outputs = plan_outputs(files, output_dir)
    out_dir = Path(output_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"{out_dir}: exists and is not a folder; give an output folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = replace(cfg, progress=False)
    settings = json.loads(json.dumps(batch_settings(cfg)))
    records = read_manifest(out_dir)

    t0 = time.perf_counter()
    n = len(files)
    results: list[BatchResult | None] = [None] * n
    finished = 0
    shas: dict[int, str | None] = {}
    why: dict[int, str | None] = {}

    def done(i: int, res: BatchResult) -> None:
        nonlocal finished
        finished += 1
        if res.status == "ok":
            res.redone = why.get(i)
            records[res.output.name] = {
                "input": str(res.input), "input_sha256": shas.get(i), "settings": settings,
                "output_sha256": _sha256(res.output), "bytes": res.n_bytes, "codec": res.codec,
            }
            _write_manifest(out_dir, records)
        results[i] = res
        if stream is not None:
            stream.write(_progress_line(finished, n, res) + "\n")
            stream.flush()

    jobs = []
    for i, (src, out) in enumerate(zip(files, outputs, strict=True)):
        shas[i] = _sha256(src)
        action, why[i] = _plan(src, out, records.get(out.name), settings, shas[i], resume,
                               force)
        if action == "skip":
            valid = output_is_valid(out)
            done(i, BatchResult(src, out, "skipped", n_bytes=valid[0], codec=valid[1]))
        elif action == "refuse":
            done(i, BatchResult(src, out, "failed", error=why[i]))
        else:
            jobs.append((i, src, out, action == "redo"))
    if jobs:
        run = _run_dask if executor == "dask" else _run_local
        run(jobs, cfg, min(workers, len(jobs)), done)
    final = [r for r in results if r is not None]
    if len(final) != n:  # pragma: no cover - every job reports exactly once
        raise RuntimeError("batch lost track of a file")
    if stream is not None:
        stream.write("\n" + format_summary(final, time.perf_counter() - t0))
        stream.flush()
    return final
