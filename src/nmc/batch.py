"""Compress many meshes into a folder of ``.nmc`` files (batch front end of paper §3.2).

Each input goes through the same path as ``nmc compress`` — :func:`nmc.mesh.io.load_mesh`, then
:func:`nmc.rate.compress` — and its file is written to ``<output_dir>/<stem>.nmc``. A batch:

* takes a folder (every mesh file in it, sorted by name), a glob pattern, or a list of paths;
* refuses two inputs with the same stem (they would write the same output);
* is resumable: an input whose output exists and has a valid ``.nmc`` preamble, header and
  section table (:func:`nmc.bitstream.read_header`) is skipped; a corrupt or truncated output
  is redone. Outputs are written to a temporary file in the output folder and renamed, so an
  interrupted batch never leaves a partial ``.nmc`` under the final name;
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
import multiprocessing
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from nmc.errors import ConfigError, MissingDependencyError, NMCError

if TYPE_CHECKING:  # the heavy modules are imported in the workers, after the thread limits
    from nmc.rate import CompressConfig

__all__ = [
    "EXECUTORS",
    "MESH_SUFFIXES",
    "BatchResult",
    "collect_inputs",
    "compress_batch",
    "format_summary",
    "output_is_valid",
    "plan_outputs",
]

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
        ``"ok"`` (compressed now), ``"skipped"`` (a valid output already existed) or
        ``"failed"``.
    n_bytes : int or None
        Size of the output file (``ok`` and ``skipped``).
    codec : str or None
        Codec recorded in the output file (``ok`` and ``skipped``).
    seconds : float
        Wall-clock time spent on this file (loading, compressing, writing); 0 when skipped.
    error : str or None
        The failure message (``failed``): an :class:`~nmc.errors.NMCError` message, or
        ``"internal error: <type>: <message>"`` for any other exception.
    """

    input: Path
    output: Path
    status: str
    n_bytes: int | None = None
    codec: str | None = None
    seconds: float = 0.0
    error: str | None = None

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


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# --- one file ---------------------------------------------------------------------------------


def _compress_one(src: Path, out: Path, cfg: CompressConfig) -> BatchResult:
    """Load, compress and write one file; never raises for a per-file problem."""
    t0 = time.perf_counter()
    try:
        from nmc.mesh.io import load_mesh
        from nmc.rate import compress

        mesh = load_mesh(src)
        enc = compress(mesh, cfg)
        _write_atomic(out, enc.data)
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


def _run_local(jobs: list[tuple[int, Path, Path]], cfg, workers: int,
               done: Callable[[int, BatchResult], None]) -> None:
    if workers == 1:
        for i, src, out in jobs:
            done(i, _compress_one(src, out, cfg))
        return
    from concurrent.futures import as_completed

    with _pool(workers) as pool:
        futures = {pool.submit(_compress_one, src, out, cfg): (i, src, out)
                   for i, src, out in jobs}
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


def _run_dask(jobs: list[tuple[int, Path, Path]], cfg, workers: int,
              done: Callable[[int, BatchResult], None]) -> None:
    dask, Callback = _import_dask()
    keys = {f"nmc-batch-{i}": (i, src, out) for i, src, out in jobs}
    tasks = [dask.delayed(_compress_one, pure=False)(src, out, cfg, dask_key_name=k)
             for k, (_, src, out) in keys.items()]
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
        for i, src, out in jobs:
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
        return f"{head}: {_fmt_bytes(r.n_bytes)} ({r.n_bytes} bytes), {r.codec}, {r.seconds:.1f} s"
    if r.status == "skipped":
        return f"{head}: skipped, {r.output.name} exists ({r.n_bytes} bytes, {r.codec})"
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


def compress_batch(inputs: str | os.PathLike | Iterable[str | os.PathLike],
                   output_dir: str | os.PathLike, cfg: CompressConfig, *, workers: int = 1,
                   executor: str = "local", resume: bool = True,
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
        Skip inputs whose output exists and reads as a valid ``.nmc`` file (see
        :func:`output_is_valid`); False recompresses and replaces every output.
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

    t0 = time.perf_counter()
    n = len(files)
    results: list[BatchResult | None] = [None] * n
    finished = 0

    def done(i: int, res: BatchResult) -> None:
        nonlocal finished
        finished += 1
        results[i] = res
        if stream is not None:
            stream.write(_progress_line(finished, n, res) + "\n")
            stream.flush()

    jobs = []
    for i, (src, out) in enumerate(zip(files, outputs, strict=True)):
        valid = output_is_valid(out) if resume and out.is_file() else None
        if valid is not None:
            done(i, BatchResult(src, out, "skipped", n_bytes=valid[0], codec=valid[1]))
        else:
            jobs.append((i, src, out))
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
