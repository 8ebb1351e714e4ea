"""``nmc view``: argument errors, and what its server sends (plain HTTP, no browser).

The browser side (decode in the page, streaming, drop zone) is tested by
``web/test/browser.test.mjs``.
"""

from __future__ import annotations

import http.client
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import icosphere

from nmc.cli import main
from nmc.mesh.core import Mesh
from nmc.mesh.io import load_mesh, save_mesh
from nmc.view import ViewConfig, make_server

GOLDEN = Path(__file__).resolve().parent / "golden"
NMC_FILE = GOLDEN / "wavelet_loop_1_2.nmc"
SRC = Path(__file__).resolve().parents[1] / "src"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture()
def web_root(tmp_path):
    """A stand-in for web/: the files the server needs to find, and one of each type."""
    root = tmp_path / "web"
    for rel, text in [("viewer/index.html", "<!doctype html><title>v</title>"),
                      ("viewer/viewer.js", "export const x = 1;\n"),
                      ("src/index.js", "export const y = 2;\n"),
                      ("src/mod.mjs", "export default 3;\n"),
                      ("node_modules/three/package.json", "{}"),
                      ("node_modules/draco3d/package.json", "{}"),
                      ("node_modules/draco3d/draco_decoder.wasm", "\0asm")]:
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


@pytest.fixture()
def mesh_path(tmp_path):
    v, f = icosphere(2)
    path = tmp_path / "sphere.ply"
    save_mesh(path, Mesh(v * 2.0 + 1.0, f))
    return path


@pytest.fixture()
def served(web_root, mesh_path):
    """A running server of the golden file and the sphere; yields (host, port)."""
    server = make_server(ViewConfig(file=NMC_FILE, original=mesh_path, web_root=web_root))
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05},
                              daemon=True)
    thread.start()
    try:
        yield server.server_address[:2], server
    finally:
        server.shutdown()
        server.server_close()
        thread.join(5)


def get(addr, path, method="GET"):
    conn = http.client.HTTPConnection(*addr, timeout=10)
    try:
        conn.request(method, path)
        r = conn.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
    finally:
        conn.close()


# --- argument errors ----------------------------------------------------------------------------


def _one_line_error(code, err, *needles):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("nmc: error: ")
    for n in needles:
        assert n in lines[0], lines[0]


def test_missing_file(capsys, tmp_path, web_root):
    code, _, err = run(capsys, "view", tmp_path / "nope.nmc", "--no-open", "--web-root", web_root)
    _one_line_error(code, err, "nope.nmc", "no such file")


def test_not_an_nmc_file(capsys, web_root, mesh_path):
    code, _, err = run(capsys, "view", mesh_path, "--no-open", "--web-root", web_root)
    _one_line_error(code, err, "sphere.ply", "not an nmc file")


def test_missing_web_root(capsys, tmp_path):
    code, _, err = run(capsys, "view", NMC_FILE, "--no-open", "--web-root", tmp_path / "none")
    _one_line_error(code, err, "web/ folder was not found", "--web-root")


def test_missing_node_modules(capsys, web_root):
    import shutil

    shutil.rmtree(web_root / "node_modules")
    code, _, err = run(capsys, "view", NMC_FILE, "--no-open", "--web-root", web_root)
    _one_line_error(code, err, "npm ci", str(web_root))


def test_port_in_use(capsys, web_root):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        code, _, err = run(capsys, "view", NMC_FILE, "--no-open", "--web-root", web_root,
                           "--port", port)
    _one_line_error(code, err, f"port {port}", "in use")


@pytest.mark.parametrize("opt, value, needle", [("--port", "70000", "--port"),
                                                ("--throttle", "0", "--throttle")])
def test_bad_numbers(capsys, web_root, opt, value, needle):
    code, _, err = run(capsys, "view", NMC_FILE, "--no-open", "--web-root", web_root, opt, value)
    _one_line_error(code, err, needle)


def test_unreadable_original(capsys, tmp_path, web_root):
    bad = tmp_path / "broken.obj"
    bad.write_text("v 0 0\nf 1 2 x\n")
    code, _, err = run(capsys, "view", NMC_FILE, bad, "--no-open", "--web-root", web_root)
    _one_line_error(code, err, "broken.obj")


# --- serving -------------------------------------------------------------------------------------


def test_serves_files_with_their_types(served):
    addr, _ = served
    want = {"/viewer/index.html": "text/html", "/viewer/viewer.js": "text/javascript",
            "/src/index.js": "text/javascript", "/src/mod.mjs": "text/javascript",
            "/node_modules/draco3d/draco_decoder.wasm": "application/wasm"}
    for path, ctype in want.items():
        status, headers, body = get(addr, path)
        assert status == 200, path
        assert headers["content-type"].split(";")[0] == ctype, path
        assert int(headers["content-length"]) == len(body) > 0


def test_serves_the_nmc_file_and_the_original(served, mesh_path):
    addr, server = served
    status, headers, body = get(addr, "/view/file.nmc")
    assert status == 200 and body == NMC_FILE.read_bytes()
    assert int(headers["content-length"]) == NMC_FILE.stat().st_size
    status, headers, _ = get(addr, "/view/file.nmc", "HEAD")
    assert status == 200 and int(headers["content-length"]) == NMC_FILE.stat().st_size

    status, _, blob = get(addr, "/view/original.mesh")
    assert status == 200
    mesh = load_mesh(mesh_path)
    assert blob[:4] == b"NMCM"
    nv, nf = struct.unpack_from("<II", blob, 4)
    assert (nv, nf) == (mesh.n_vertices, mesh.n_faces)
    assert len(blob) == 12 + 12 * nv + 12 * nf
    pos = np.frombuffer(blob, "<f4", 3 * nv, 12).reshape(-1, 3)
    faces = np.frombuffer(blob, "<u4", 3 * nf, 12 + 12 * nv).reshape(-1, 3)
    np.testing.assert_array_equal(pos, mesh.vertices.astype(np.float32))
    np.testing.assert_array_equal(faces, mesh.faces)

    status, headers, _ = get(addr, "/")
    assert status == 302
    assert headers["location"] == server.page_path
    assert "file=/view/file.nmc" in server.page_path
    assert "original=/view/original.mesh" in server.page_path


def test_refuses_paths_outside_the_root_and_listings(served):
    addr, _ = served
    assert get(addr, "/../../../../etc/passwd")[0] == 404
    assert get(addr, "/viewer/")[0] == 200  # index.html
    assert get(addr, "/node_modules/")[0] == 404  # no listing


def test_without_original_there_is_none(web_root):
    server = make_server(ViewConfig(file=NMC_FILE, web_root=web_root))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        assert get(server.server_address[:2], "/view/original.mesh")[0] == 404
        assert "original" not in server.page_path
    finally:
        server.shutdown()
        server.server_close()


def test_throttle_limits_the_rate(web_root):
    """The golden file (1,142 bytes) at 2,000 bytes/s takes at least 0.5 s (a lower bound)."""
    size = NMC_FILE.stat().st_size
    rate = 2000
    server = make_server(ViewConfig(file=NMC_FILE, web_root=web_root, throttle=rate))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        t = time.monotonic()
        status, _, body = get(server.server_address[:2], "/view/file.nmc")
        took = time.monotonic() - t
    finally:
        server.shutdown()
        server.server_close()
    assert status == 200 and len(body) == size
    assert took >= (size - rate // 20) / rate * 0.95, took
    assert took < 10


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_stops_cleanly(web_root, sig):
    env = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "nmc", "view", str(NMC_FILE), "--no-open",
                             "--web-root", str(web_root)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("http://127.0.0.1:") and "/viewer/?file=" in url, url
        host_port = url.split("/")[2]
        host, port = host_port.split(":")
        assert get((host, int(port)), "/view/file.nmc")[2] == NMC_FILE.read_bytes()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "stopped" in err
