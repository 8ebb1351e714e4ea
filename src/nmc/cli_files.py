"""Files of the ``nmc`` command line: outputs claimed up front, inputs from files or stdin.

An output is claimed (:meth:`Outputs.claim`) before any heavy work: the folder is created if
needed and a uniquely named temporary file is made next to the output, which proves the place
writable. The result is written to that temporary file and then given its final name: without
``--force`` by a hard link, which fails if the name exists meanwhile (of two commands writing one
output, the later one gets an error and the earlier file stays); with ``--force`` by a rename.
Files get the mode a new file gets under the umask. :meth:`Outputs.cleanup` removes the temporary
files, and after a failure the folders the command created. ``-`` reads standard input, ``-o -``
writes standard output.
"""

from __future__ import annotations

import errno
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from nmc.errors import BitstreamError, ConfigError, NMCError, OutputError, OutputExistsError

__all__ = ["NMC_MAGIC", "READ_EXT", "STDIO", "WRITE_EXT", "Claim", "Outputs",
           "decode_named", "link_exclusive", "load_input", "new_file_mode", "read_input"]

STDIO = "-"
NMC_MAGIC = b"NMC\x00"
#: Mesh formats for ``--input-format`` (readers) and ``--format`` (writers), with the extension
#: a temporary file gets.
READ_EXT = {"obj": ".obj", "ply": ".ply", "off": ".off", "stl": ".stl", "gltf": ".glb",
            "drc": ".drc"}
WRITE_EXT = {"obj": ".obj", "ply": ".ply", "off": ".off", "stl": ".stl", "glb": ".glb",
             "drc": ".drc"}


def new_file_mode() -> int:
    """The permission bits a new file gets under the process's umask (0o644 under 022)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def _os_error(what: str, path, exc: OSError) -> OutputError:
    return OutputError(f"cannot {what} {path}: {exc.strerror or exc}; choose a place you can "
                       "write to")


@dataclass
class Claim:
    """One output: ``path`` None means standard output."""

    path: Path | None
    tmp: Path | None
    force: bool
    suffix: str

    @property
    def name(self) -> str:
        return "standard output" if self.path is None else str(self.path)


def link_exclusive(tmp: Path, out: Path) -> None:
    """Give the file ``tmp`` the name ``out`` (same folder); FileExistsError if ``out`` exists.

    A hard link is atomic and fails on an existing name; where the file system has no hard links
    the name is created exclusively first and then replaced.
    """
    try:
        os.link(tmp, out)
    except FileExistsError:
        raise
    except OSError as e:  # a file system without hard links: claim the name, then rename
        if e.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK,
                           errno.ENOSYS, errno.EACCES):
            raise
        os.close(os.open(out, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        os.replace(tmp, out)
        return
    os.unlink(tmp)


class Outputs:
    """The outputs of one command: claimed up front, committed at the end, cleaned on failure."""

    def __init__(self) -> None:
        self.claims: list[Claim] = []
        self.dirs: list[Path] = []
        self.mode = new_file_mode()
        self._stdin: bytes | None = None
        self.stdout_used = False

    def make_dirs(self, folder: Path, option: str, target: Path | None = None) -> None:
        """Create ``folder`` and missing parents (remembered for removal on failure).

        ``target`` (default ``folder``) is the path named in messages, after ``option``.
        """
        missing = []
        anc = folder
        while not anc.exists() and not anc.is_symlink() and anc != anc.parent:
            missing.append(anc)
            anc = anc.parent
        if anc.exists() and not anc.is_dir():
            raise OutputError(f"{option} {target or folder}: {anc} is a file, not a folder; "
                              "choose a path inside a folder")
        for d in reversed(missing):
            try:
                d.mkdir()
            except FileExistsError:
                continue
            except OSError as e:
                raise _os_error("create the folder", d, e) from None
            self.dirs.append(d)

    def claim(self, path: str, *, force: bool, inputs: Sequence[str] = (), option: str = "-o",
              mesh: bool = False, stdout_format: str | None = None, ext: str = ".nmc") -> Claim:
        """Check an output path and reserve a temporary file next to it.

        ``mesh`` outputs need a writable mesh extension (or ``stdout_format`` for ``-``);
        ``ext`` is the extension a suggested file name gets in messages.
        """
        if path == STDIO:
            if self.stdout_used:
                raise ConfigError("only one output can be - (standard output)")
            self.stdout_used = True
            suffix = ext
            if mesh:
                if stdout_format is None:
                    raise ConfigError(f"{option} - writes a mesh to standard output: give its "
                                      f"format with --format ({', '.join(WRITE_EXT)})")
                suffix = WRITE_EXT[stdout_format]
            c = Claim(None, None, force, suffix)
            self.claims.append(c)
            return c
        out = Path(path)
        for p in inputs:
            if p != STDIO and out.exists() and Path(p).exists() and out.samefile(p):
                raise OutputExistsError(f"{option} {out} is an input file; choose another "
                                        "output path")
        if out.is_dir():
            raise OutputError(f"{option} {out} is a folder; give a file name, e.g. "
                              f"{out / ('name' + ('.ply' if mesh else ext))}")
        if out.exists() or out.is_symlink():
            if not force:
                raise OutputExistsError(f"{out} exists; pass --force to overwrite it or choose "
                                        f"another {option}")
            if not out.is_file():
                raise OutputError(f"{out} exists and is not a regular file; choose another "
                                  f"{option}")
        if mesh and stdout_format is None and out.suffix.lower() not in WRITE_EXT.values():
            raise ConfigError(f"{option} {out}: cannot write mesh files ending in "
                              f"{out.suffix or '(no extension)'!r}; use one of "
                              f"{', '.join(WRITE_EXT.values())}")
        parent = out.parent
        self.make_dirs(parent, option, out)
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=f".tmp{out.suffix}",
                                       dir=parent)
        except OSError as e:
            raise _os_error("write", out, e) from None
        os.close(fd)
        c = Claim(out, Path(tmp), force, out.suffix)
        self.claims.append(c)
        return c

    def commit(self, claim: Claim, write: Callable[[Path], None]) -> str:
        """``write(path)`` the result to the claim's temporary file, then give it its name."""
        if claim.path is None:
            with tempfile.TemporaryDirectory(prefix="nmc-") as d:
                p = Path(d) / f"stdout{claim.suffix}"
                write(p)
                data = p.read_bytes()
            sys.stdout.buffer.write(data)
            sys.stdout.buffer.flush()
            return claim.name
        tmp, out = claim.tmp, claim.path
        try:
            write(tmp)
            os.chmod(tmp, self.mode)
            if claim.force:
                os.replace(tmp, out)
            else:
                link_exclusive(tmp, out)
        except FileExistsError:
            raise OutputExistsError(f"{out} was created by another command while this one ran; "
                                    "it was left as it is (pass --force to replace it)") from None
        except OSError as e:
            raise _os_error("write", out, e) from None
        finally:
            if tmp.exists():
                tmp.unlink()
        return claim.name

    def write_bytes(self, claim: Claim, data: bytes) -> str:
        return self.commit(claim, lambda p: p.write_bytes(data))

    def write_mesh(self, claim: Claim, mesh, fmt: str | None = None) -> str:
        from nmc.mesh.io import save_mesh

        kw = {"format": fmt} if fmt else {}
        return self.commit(claim, lambda p: save_mesh(p, mesh, overwrite=True, **kw))

    def cleanup(self, failed: bool) -> None:
        for c in self.claims:
            if c.tmp is not None and c.tmp.exists():
                c.tmp.unlink()
        if failed:
            for d in reversed(self.dirs):
                try:
                    d.rmdir()
                except OSError:
                    pass

    # --- inputs -----------------------------------------------------------------------------

    def stdin(self) -> bytes:
        if self._stdin is not None:
            raise ConfigError("only one input can be - (standard input)")
        self._stdin = sys.stdin.buffer.read()
        return self._stdin


def read_input(path: str, outs: Outputs) -> tuple[str, bytes]:
    """``(name for messages, bytes)`` of an input file or of standard input."""
    from nmc.mesh.io import MeshFileNotFoundError

    if path == STDIO:
        return "<stdin>", outs.stdin()
    src = Path(path)
    if not src.exists():
        raise MeshFileNotFoundError(f"{src} does not exist; check the path")
    if not src.is_file():
        raise ConfigError(f"{src} is not a file")
    try:
        return str(src), src.read_bytes()
    except OSError as e:
        raise NMCError(f"{src}: cannot read ({e.strerror or e})") from None


def _named(name: str, exc: Exception) -> NMCError:
    """``exc`` as an NMCError whose message starts with the file's name."""
    msg = str(exc) or type(exc).__name__
    if not isinstance(exc, NMCError):
        return BitstreamError(f"{name}: cannot be decoded, the file is corrupt "
                              f"({type(exc).__name__}: {msg})")
    return exc if msg.startswith(name) else type(exc)(f"{name}: {msg}")


def decode_named(name: str, data: bytes, fn: Callable, *a, **kw):
    """``fn(data, ...)`` of the ``.nmc`` decoder, its errors naming the file."""
    try:
        return fn(data, *a, **kw)
    except (Exception, MemoryError) as e:  # noqa: BLE001 - untrusted bytes: one clear line
        raise _named(name, e) from None


def _is_nmc(path: str) -> bool:
    p = Path(path)
    if not p.is_file():
        return False
    if p.suffix.lower() == ".nmc":
        return True
    with p.open("rb") as fh:
        return fh.read(4) == NMC_MAGIC


def load_input(path: str, outs: Outputs, fmt: str | None = None, nmc_ok: bool = False):
    """A mesh from a file or standard input; with ``nmc_ok``, an ``.nmc`` file is decoded."""
    from nmc.mesh.io import load_mesh

    if path != STDIO:
        if nmc_ok and _is_nmc(path):
            from nmc.decode import decompress

            name, data = read_input(path, outs)
            return decode_named(name, data, decompress)
        return load_mesh(path, format=fmt) if fmt else load_mesh(path)
    data = outs.stdin()
    if nmc_ok and data[:4] == NMC_MAGIC:
        from nmc.decode import decompress

        return decode_named("<stdin>", data, decompress)
    if fmt is None:
        raise ConfigError(f"reading a mesh from standard input (-) needs its format: give "
                          f"--input-format ({', '.join(READ_EXT)})")
    with tempfile.TemporaryDirectory(prefix="nmc-") as d:
        p = Path(d) / f"stdin{READ_EXT[fmt]}"
        p.write_bytes(data)
        try:
            return load_mesh(p, format=fmt)
        except NMCError as e:
            raise type(e)(str(e).replace(str(p), "<stdin>")) from None


