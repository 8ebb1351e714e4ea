"""Headless shaded renders of meshes, side by side from one view, with labels.

A small z-buffer rasterizer in numba (orthographic camera, per-pixel interpolated vertex normals,
two-light Lambert + ambient shading). It needs no display, no OpenGL and no system package; the PNG
is written with Pillow.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from nmc.mesh.core import Mesh, bbox_frame, unit_normals


@njit(cache=True)
def _rasterize(px, py, depth, normals, faces, width, height):  # pragma: no cover - numba
    zbuf = np.full((height, width), np.inf)
    nbuf = np.zeros((height, width, 3))
    for t in range(faces.shape[0]):
        i0, i1, i2 = faces[t, 0], faces[t, 1], faces[t, 2]
        x0, y0, x1, y1, x2, y2 = px[i0], py[i0], px[i1], py[i1], px[i2], py[i2]
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if area == 0.0:
            continue
        xmin = max(int(np.floor(min(x0, min(x1, x2)))), 0)
        xmax = min(int(np.ceil(max(x0, max(x1, x2)))), width - 1)
        ymin = max(int(np.floor(min(y0, min(y1, y2)))), 0)
        ymax = min(int(np.ceil(max(y0, max(y1, y2)))), height - 1)
        inv = 1.0 / area
        for y in range(ymin, ymax + 1):
            cy = y + 0.5
            for x in range(xmin, xmax + 1):
                cx = x + 0.5
                w0 = ((x1 - cx) * (y2 - cy) - (x2 - cx) * (y1 - cy)) * inv
                w1 = ((x2 - cx) * (y0 - cy) - (x0 - cx) * (y2 - cy)) * inv
                w2 = 1.0 - w0 - w1
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                z = w0 * depth[i0] + w1 * depth[i1] + w2 * depth[i2]
                if z < zbuf[y, x]:
                    zbuf[y, x] = z
                    for k in range(3):
                        nbuf[y, x, k] = (w0 * normals[i0, k] + w1 * normals[i1, k]
                                         + w2 * normals[i2, k])
    return zbuf, nbuf


def _view_rotation(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(e), -np.sin(e)], [0, np.sin(e), np.cos(e)]])
    return rx @ rz


def render_image(mesh: Mesh, *, size: int = 600, frame=None, rotation: np.ndarray | None = None,
                 color=(0.72, 0.74, 0.80)) -> np.ndarray:
    """Render one mesh to an RGB image.

    Parameters
    ----------
    mesh : Mesh
    size : int
        Image width and height in pixels.
    frame : nmc.mesh.Frame, optional
        Normalization frame (defaults to the mesh's own bounding box); pass the original's frame
        to render several meshes identically.
    rotation : (3, 3) float, optional
        View rotation applied in the normalized frame; the camera looks down -z.

    Returns
    -------
    (size, size, 3) uint8
    """
    frame = frame or bbox_frame(mesh.vertices, mesh.faces)
    rot = _view_rotation(30.0, -60.0) if rotation is None else rotation
    v = frame.apply(mesh.vertices) @ rot.T
    n = unit_normals(v, mesh.faces)
    scale = size * 0.9
    px = v[:, 0] * scale + size / 2
    py = size / 2 - v[:, 1] * scale
    zbuf, nbuf = _rasterize(px, py, -v[:, 2], n, mesh.faces, size, size)
    hit = np.isfinite(zbuf)
    nn = nbuf / np.maximum(np.linalg.norm(nbuf, axis=2, keepdims=True), 1e-30)
    lights = [(np.array([0.4, 0.5, 0.77]), 0.75), (np.array([-0.6, -0.2, 0.5]), 0.25)]
    shade = np.full(hit.shape, 0.18)
    for d, w in lights:
        d = d / np.linalg.norm(d)
        shade += w * np.abs(nn @ d)
    img = np.ones((size, size, 3))
    img[hit] = np.clip(shade[hit, None] * np.asarray(color), 0, 1)
    return (img * 255).astype(np.uint8)


def render_side_by_side(meshes: Sequence[Mesh], labels: Sequence[str] | None = None, *,
                        size: int = 600, reference: Mesh | None = None,
                        azimuth: float = 30.0, elevation: float = -60.0) -> np.ndarray:
    """Render several meshes from the same view and place them in one row with labels.

    The view frame is the bounding box of ``reference`` (default: the first mesh), so every panel
    shows the same region at the same scale.

    Returns
    -------
    (size + label band, size * len(meshes), 3) uint8
    """
    from PIL import Image, ImageDraw, ImageFont

    ref = reference or meshes[0]
    frame = bbox_frame(ref.vertices, ref.faces)
    rot = _view_rotation(azimuth, elevation)
    panels = [render_image(m, size=size, frame=frame, rotation=rot) for m in meshes]
    band = 28
    canvas = Image.new("RGB", (size * len(panels), size + band), "white")
    draw = ImageDraw.Draw(canvas)
    try:
        font = ImageFont.load_default(size=18)
    except TypeError:  # Pillow < 10.1 has no sized default font
        font = ImageFont.load_default()
    for i, p in enumerate(panels):
        canvas.paste(Image.fromarray(p), (i * size, band))
        if labels:
            draw.text((i * size + 8, 4), labels[i], fill=(0, 0, 0), font=font)
    return np.asarray(canvas)


def save_png(path, image: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 image as PNG."""
    from PIL import Image

    Image.fromarray(image).save(path)
