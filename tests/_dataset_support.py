"""Small grasp manifests made from the human hand model (no ../shared needed): power grasps on handles."""
from __future__ import annotations

from pathlib import Path

import numpy as np

CLOSURES = (0.5, 0.6, 0.7)


def handle_manifest(folder: Path, closures=CLOSURES, frames: int = 2, bad_mesh: bool = False) -> Path:
    """A TOML manifest of one entry per closure: ``frames`` keypoint frames (closure, closure + 0.02, ...) on the
    handle fitted to the first; categories alternate. ``bad_mesh`` adds an entry whose mesh file is not a mesh."""
    from retarget.study.handle import closed_hand, handle_grasp

    folder = Path(folder)
    lines = []
    for i, c in enumerate(closures):
        sub = folder / f"h{i}"
        g = handle_grasp(sub, closure=c, name=f"handle{i}")
        np.save(sub / "keypoints.npy", np.stack([closed_hand(c + 0.02 * j) for j in range(frames)]))
        np.save(sub / "pose.npy", g.T_world_object)
        lines += ["[[grasp]]", f'name = "handle{i}"', f'keypoints = "h{i}/keypoints.npy"', f'object = "h{i}/handle{i}.obj"',
                  f'T_world_object = "h{i}/pose.npy"', f'category = "{"handle" if i % 2 == 0 else "grip"}"',
                  'intent = "hold"', 'gravity_dir = [0.0, 0.0, -1.0]', ""]
    if bad_mesh:
        (folder / "broken.obj").write_text("this is not a mesh\n")
        lines += ["[[grasp]]", 'name = "broken"', 'keypoints = "h0/keypoints.npy"', 'object = "broken.obj"',
                  'T_world_object = "h0/pose.npy"', 'category = "handle"', ""]
    path = folder / "grasps.toml"
    path.write_text("\n".join(lines))
    return path
