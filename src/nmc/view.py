"""``nmc view``: the browser viewer of an ``.nmc`` file (and, optionally, its original mesh).

A small local HTTP server (standard library only, bound to 127.0.0.1) with the ``web/`` folder of
the source tree as its root, so that the viewer page (``/viewer/``), the JavaScript decoder
(``/src/index.js``) and its packages (``/node_modules/three``, ``/node_modules/draco3d``) load as
they do from any static server. Two more paths carry the data:

* ``/view/file.nmc``: the ``.nmc`` file, sent in chunks as it is read (``Content-Length`` set),
  so the page can decode each level of a progressive file as soon as its bytes are in
  (docs/format.md §3.5, "Prefixes"); ``--throttle`` limits the rate, to watch that happen;
* ``/view/original.mesh``: the original mesh, read with :func:`nmc.mesh.io.load_mesh`, in the
  binary layout of :func:`encode_mesh` (what ``web/viewer/viewer.js`` reads).

The page is ``/viewer/?file=/view/file.nmc[&original=/view/original.mesh]&name=NAME``; ``/``
redirects there. The decode itself happens in the browser (paper §3.5: base mesh, subdivision,
displacements), not here.
"""

from __future__ import annotations

import argparse
import errno
import http.server
import logging
import os
import signal
import struct
import sys
import threading
import time
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

from nmc.errors import ConfigError, NotAnNMCFileError

log = logging.getLogger("nmc.view")

#: Magic of the original-mesh layout of :func:`encode_mesh`.
MESH_MAGIC = b"NMCM"
#: Bytes per read (and per write) when the .nmc file is sent without a throttle.
CHUNK = 64 * 1024
#: Path of the served .nmc file and of the original mesh.
FILE_PATH = "/view/file.nmc"
ORIGINAL_PATH = "/view/original.mesh"
#: Content types by extension; ES modules must be served as JavaScript, wasm as wasm.
MIME = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".mjs": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".json": "application/json",
    ".wasm": "application/wasm",
    ".png": "image/png",
    ".svg": "image/svg+xml",
    ".nmc": "application/octet-stream",
    ".mesh": "application/octet-stream",
}


@dataclass(frozen=True)
class ViewConfig:
    """What ``nmc view`` serves."""

    file: Path
    """The ``.nmc`` file."""
    original: Path | None = None
    """The original mesh (any format :func:`nmc.mesh.io.load_mesh` reads), or None."""
    port: int = 0
    """TCP port on 127.0.0.1; 0 lets the system choose a free one."""
    throttle: int | None = None
    """Most bytes per second when sending the ``.nmc`` file; None: as fast as possible."""
    web_root: Path | None = None
    """The ``web/`` folder to serve; None: the one of this source checkout."""


def find_web_root(explicit: Path | None = None) -> Path:
    """The ``web/`` folder to serve: ``explicit``, or the one next to ``src/`` of this checkout.

    Raises ConfigError when it (or its ``node_modules`` with three and draco3d) is missing.
    """
    root = Path(explicit) if explicit is not None else Path(__file__).resolve().parents[2] / "web"
    if not (root / "viewer" / "index.html").is_file() or not (root / "src").is_dir():
        raise ConfigError(f"the viewer's web/ folder was not found at {root} (it needs "
                          "viewer/index.html and src/); run nmc view from a source checkout of "
                          "nmc, or give --web-root DIR")
    for pkg in ("three", "draco3d"):
        if not (root / "node_modules" / pkg / "package.json").is_file():
            raise ConfigError(f"{root / 'node_modules' / pkg} is missing: run `npm ci` in "
                              f"{root}")
    return root


def check_nmc_file(path: Path) -> int:
    """Size in bytes of ``path`` after checking that it exists and starts like an .nmc file."""
    if not path.exists():
        raise ConfigError(f"{path}: no such file")
    if not path.is_file():
        raise ConfigError(f"{path} is not a file")
    with open(path, "rb") as fh:
        head = fh.read(4)
    if head != b"NMC\0":
        raise NotAnNMCFileError(f"{path} is not an nmc file (it does not start with the bytes "
                                "'NMC\\0'); give a file written by nmc compress")
    return path.stat().st_size


def encode_mesh(vertices, faces) -> bytes:
    """The original-mesh layout the viewer reads (little-endian).

    ``"NMCM"``, ``u32 V``, ``u32 F``, then ``f32[3V]`` positions and ``u32[3F]`` vertex indices.
    vertices: (V, 3) float; faces: (F, 3) int.
    """
    import numpy as np

    v = np.ascontiguousarray(vertices, dtype="<f4").reshape(-1, 3)
    f = np.ascontiguousarray(faces, dtype="<u4").reshape(-1, 3)
    return MESH_MAGIC + struct.pack("<II", len(v), len(f)) + v.tobytes() + f.tobytes()


def _load_original(path: Path) -> bytes:
    from nmc.mesh.io import load_mesh

    mesh = load_mesh(path)
    return encode_mesh(mesh.vertices, mesh.faces)


class _Handler(http.server.SimpleHTTPRequestHandler):
    """Static files of the web root, plus the two data paths of the module docstring."""

    server: _Server
    extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map, **MIME}
    server_root = "."  # the web root, set per server by a subclass (make_server)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, directory=str(self.server_root), **kwargs)

    def log_message(self, format: str, *args) -> None:  # noqa: A002 - base-class signature
        log.debug("%s %s", self.address_string(), format % args)

    def end_headers(self) -> None:
        self.send_header("Cache-Control", "no-cache")
        super().end_headers()

    def list_directory(self, path):
        self.send_error(404, "no directory listings")
        return None

    def _route(self, head_only: bool) -> bool:
        path = urllib.parse.urlsplit(self.path).path
        if path == "/":
            self.send_response(302)
            self.send_header("Location", self.server.page_path)
            self.send_header("Content-Length", "0")
            self.end_headers()
            return True
        if path == FILE_PATH:
            self._send_file(head_only)
            return True
        if path == ORIGINAL_PATH and self.server.original is not None:
            self._send_bytes(self.server.original, head_only)
            return True
        return False

    def _send_bytes(self, data: bytes, head_only: bool) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        if not head_only:
            self.wfile.write(data)

    def _send_file(self, head_only: bool) -> None:
        """The .nmc file in chunks, at most ``throttle`` bytes per second when set."""
        path, rate = self.server.file, self.server.throttle
        try:
            fh = open(path, "rb")
        except OSError as e:
            self.send_error(404, f"{path}: {e.strerror}")
            return
        with fh:
            size = fh.seek(0, 2)
            fh.seek(0)
            self.send_response(200)
            self.send_header("Content-Type", "application/octet-stream")
            self.send_header("Content-Length", str(size))
            self.end_headers()
            if head_only:
                return
            chunk = CHUNK if rate is None else max(1, min(CHUNK, rate // 20))
            start, sent = time.monotonic(), 0
            while sent < size:  # (what the file holds at the request; Content-Length says so)
                block = fh.read(min(chunk, size - sent))
                if not block:
                    break
                self.wfile.write(block)
                self.wfile.flush()
                sent += len(block)
                if rate is not None:
                    wait = start + sent / rate - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)

    def do_GET(self) -> None:  # noqa: N802 - base-class name
        try:
            if not self._route(False):
                super().do_GET()
        except (BrokenPipeError, ConnectionResetError):
            log.debug("client went away during %s", self.path)

    def do_HEAD(self) -> None:  # noqa: N802 - base-class name
        if not self._route(True):
            super().do_HEAD()


class _Server(http.server.ThreadingHTTPServer):
    daemon_threads = True
    file: Path
    original: bytes | None
    throttle: int | None
    page_path: str


def make_server(cfg: ViewConfig) -> _Server:
    """A bound (not yet serving) server for ``cfg``; every argument is checked first.

    Raises ConfigError (missing file, web/ or node_modules, bad port or throttle, port in use),
    NotAnNMCFileError, or the mesh reader's errors for ``original``.
    """
    if not 0 <= cfg.port <= 65535:
        raise ConfigError(f"--port must be between 0 and 65535, got {cfg.port}")
    if cfg.throttle is not None and cfg.throttle < 1:
        raise ConfigError(f"--throttle must be at least 1 byte per second, got {cfg.throttle}")
    check_nmc_file(Path(cfg.file))
    root = find_web_root(cfg.web_root)
    original = _load_original(Path(cfg.original)) if cfg.original is not None else None
    handler = type("Handler", (_Handler,), {"server_root": str(root)})
    try:
        server = _Server(("127.0.0.1", cfg.port), handler)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise ConfigError(f"port {cfg.port} on 127.0.0.1 is in use; choose another --port "
                              "(0 picks a free one)") from None
        raise ConfigError(f"cannot listen on 127.0.0.1:{cfg.port}: {e.strerror}") from None
    server.file, server.original, server.throttle = Path(cfg.file), original, cfg.throttle
    query = {"file": FILE_PATH}
    if original is not None:
        query["original"] = ORIGINAL_PATH
    query["name"] = Path(cfg.file).name
    server.page_path = "/viewer/?" + urllib.parse.urlencode(query, safe="/")
    return server


def server_url(server: _Server) -> str:
    """The viewer page's URL on a server of :func:`make_server`."""
    host, port = server.server_address[:2]
    return f"http://{host}:{port}{server.page_path}"


def add_view_arguments(sp: argparse.ArgumentParser) -> None:
    """The options of ``nmc view``."""
    sp.add_argument("file", type=Path, help=".nmc file to view")
    sp.add_argument("original", type=Path, nargs="?", default=None,
                    help="the original mesh, shown beside it (.obj .ply .off .stl .glb .drc)")
    sp.add_argument("--port", type=int, default=0,
                    help="port on 127.0.0.1 (default: 0, a free one)")
    sp.add_argument("--no-open", action="store_true",
                    help="only print the URL; do not open a browser")
    sp.add_argument("--throttle", type=int, default=None, metavar="BYTES_PER_S",
                    help="send the .nmc file at most this fast, to watch the levels of a "
                         "progressive file appear one by one (default: no limit)")
    sp.add_argument("--web-root", type=Path, default=None, metavar="DIR",
                    help="the web/ folder to serve (default: the one of this checkout)")


def _has_display() -> bool:
    """Whether a graphical browser can open here (else webbrowser may start a text browser)."""
    return (sys.platform in ("darwin", "win32") or any(
        os.environ.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY", "BROWSER")))


def _stop_on_sigterm() -> None:
    """SIGTERM stops the server as Ctrl-C does (a clean exit, status 0)."""
    def stop(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, stop)


def cmd_view(args: argparse.Namespace) -> int:
    """Serve until Ctrl-C (or SIGTERM); the URL goes to standard output."""
    server = make_server(ViewConfig(file=args.file, original=args.original, port=args.port,
                                    throttle=args.throttle, web_root=args.web_root))
    url = server_url(server)
    sys.stdout.write(f"{url}\n")
    sys.stdout.flush()
    if not args.quiet:
        sys.stderr.write("nmc view: serving on 127.0.0.1 (Ctrl-C stops)\n")
    if not args.no_open:
        if _has_display():
            import webbrowser

            threading.Thread(target=webbrowser.open, args=(url,), daemon=True).start()
        elif not args.quiet:
            sys.stderr.write("nmc view: no display here; open the URL in a browser (an SSH "
                             "tunnel, e.g. ssh -L PORT:127.0.0.1:PORT, reaches it remotely)\n")
    _stop_on_sigterm()
    try:
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        if not args.quiet:
            sys.stderr.write("nmc view: stopped\n")
    finally:
        server.server_close()
    return 0
