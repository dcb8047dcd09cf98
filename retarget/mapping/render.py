"""A PNG of one mapped frame as it was mapped: the robot's collision geometry at (q, wrist pose), the targets it
aimed at, its own keypoints on them, and optionally an object. Matplotlib (Agg, no display or GL needed), three
orthogonal views of the hand frame plus a perspective one, axes in millimetres in the keypoints' frame.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hands.fileio import atomic_write

from ..errors import RetargetError
from ..validation.hand_geometry import hand_geometry


def _view_directions(T_world_wrist: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """(title, direction the camera looks from) in world coordinates: the robot root's own axes, so that the
    first view faces the palm whatever frame the keypoints are in."""
    R = T_world_wrist[:3, :3]
    return [("palm side (root +x)", R[:, 0]), ("radial side (root +y)", R[:, 1]),
            ("from the fingertips (root +z)", R[:, 2]), ("oblique", R @ np.array([1.0, 0.6, 0.4]))]


def render_frame(hand, q, T_world_wrist, path, *, targets=None, robot_keypoints=None, human_keypoints=None,
                 object_mesh=None, T_world_object=None, title: str = "", dpi: int = 110) -> Path:
    """Write the PNG ``path`` of ``hand`` at full joint vector ``q`` and root pose ``T_world_wrist`` (4,4);
    ``targets`` / ``robot_keypoints`` (K,3) are drawn as points joined by error segments, ``human_keypoints``
    (21,3) as the human hand's skeleton (green); ``object_mesh`` (a trimesh) at ``T_world_object``."""
    import matplotlib  # deferred: matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # deferred: matplotlib
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # deferred: mpl_toolkits

    q = hand.check_q(q)
    T = np.asarray(T_world_wrist, float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not np.all(np.isfinite(q)):
        raise RetargetError("this frame has no finite configuration (a skipped frame?): nothing to render")
    geo = hand_geometry(hand)
    poses = geo.poses(q, T)
    tris = [(s.mesh.vertices @ P[:3, :3].T + P[:3, 3])[s.mesh.faces] for s, P in zip(geo.shapes, poses)]
    hand_tris = np.concatenate(tris) * 1e3
    obj_tris = None
    if object_mesh is not None:
        To = np.eye(4) if T_world_object is None else np.asarray(T_world_object, float)
        obj_tris = (np.asarray(object_mesh.vertices) @ To[:3, :3].T + To[:3, 3])[np.asarray(object_mesh.faces)] * 1e3
    # frame the hand's keypoints (a forearm link, e.g. the Shadow's, would otherwise shrink the fingers), else
    # the whole geometry
    pts = [np.asarray(a, float) * 1e3 for a in (targets, robot_keypoints, human_keypoints) if a is not None]
    allp = np.concatenate(pts) if pts else hand_tris.reshape(-1, 3)
    centre = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    half = 0.6 * float(np.max(allp.max(axis=0) - allp.min(axis=0))) + (25.0 if pts else 0.0)

    fig = plt.figure(figsize=(12, 9))
    for i, (name, d) in enumerate(_view_directions(T)):
        ax = fig.add_subplot(2, 2, i + 1, projection="3d")
        ax.add_collection3d(Poly3DCollection(hand_tris, facecolor=(0.55, 0.6, 0.75, 0.55), edgecolor="none"))
        if obj_tris is not None:
            ax.add_collection3d(Poly3DCollection(obj_tris, facecolor=(0.85, 0.6, 0.3, 0.25), edgecolor="none"))
        if human_keypoints is not None:
            h = np.asarray(human_keypoints) * 1e3
            for f in range(5):  # wrist -> the four joints of each finger
                chain = h[[0] + list(range(1 + 4 * f, 5 + 4 * f))]
                ax.plot(*chain.T, color="green", lw=1.0, alpha=0.8, label="human hand" if f == 0 else None)
        if targets is not None:
            t = np.asarray(targets) * 1e3
            ax.scatter(*t.T, color="red", s=18, depthshade=False, label="human targets")
        if robot_keypoints is not None:
            r = np.asarray(robot_keypoints) * 1e3
            ax.scatter(*r.T, color="blue", s=12, depthshade=False, label="robot keypoints")
            if targets is not None:
                for a, b in zip(t, r):
                    ax.plot(*np.stack([a, b]).T, color="black", lw=0.8)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x mm"), ax.set_ylabel("y mm"), ax.set_zlabel("z mm")
        d = d / np.linalg.norm(d)  # matplotlib's camera sits along (cos e cos a, cos e sin a, sin e)
        ax.view_init(elev=float(np.degrees(np.arcsin(np.clip(d[2], -1, 1)))),
                     azim=float(np.degrees(np.arctan2(d[1], d[0]))))
        ax.set_title(name, fontsize=9)
        if i == 0 and (targets is not None or robot_keypoints is not None):
            ax.legend(loc="upper left", fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as f:
        fig.savefig(f, dpi=dpi, format="png")
    plt.close(fig)
    return path
