"""A :class:`Scene` drawn on a matplotlib 3-D axis (shaded triangles, points, lines): still pictures of grasps
for reports and the demo, without a browser or an OpenGL context."""
from __future__ import annotations

import numpy as np

from .scene import Scene


def draw_scene(ax, scene: Scene, center=None, radius: float | None = None, max_faces: int = 8000,
               elev: float = 20.0, azim: float = -60.0) -> None:
    """Draw every layer on ``ax`` (projection="3d"); meshes shaded by a head light, decimated to ``max_faces``
    faces by even subsampling (a picture, not a measurement). ``center``/``radius`` frame the view (default: all)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # deferred: mpl_toolkits

    ax.view_init(elev=elev, azim=azim)
    e, a = np.radians(elev), np.radians(azim)
    eye = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    for layer in scene.layers:
        v = np.asarray(layer.vertices, float)
        if layer.kind == "mesh":
            f = np.asarray(layer.faces)
            if len(f) > max_faces:
                f = f[np.linspace(0, len(f) - 1, max_faces).astype(int)]
            tri = v[f]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            shade = 0.35 + 0.65 * np.abs(n @ eye)
            colors = np.clip(np.outer(shade, layer.rgb), 0, 1)
            ax.add_collection3d(Poly3DCollection(tri, facecolors=colors, edgecolors="none",
                                                 alpha=0.45 if layer.name != scene.layers[0].name else 1.0))
        elif layer.kind == "points":
            ax.scatter(*v.T, color=layer.rgb, s=12 if layer.name == "contacts" else 6, depthshade=False)
        else:
            for i, j in np.asarray(layer.faces):
                ax.plot(*v[[i, j]].T, color=layer.rgb, lw=1.5)
    lo, hi = scene.bounds()
    c = (lo + hi) / 2 if center is None else np.asarray(center, float)
    r = float(np.max(hi - lo)) / 2 if radius is None else radius
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_axis_off()
