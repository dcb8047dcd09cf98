"""Small grasp manifests made from the human hand model (no ../shared needed): power grasps on handles; and what
the dataset tests compare and run (rows of two builds, a build interrupted by SIGINT)."""
from __future__ import annotations

import math
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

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


def read_rows(folder) -> list[dict]:
    """The annotations of a dataset folder as dicts."""
    from retarget.dataset import read_annotations

    return read_annotations(folder).to_pylist()


def assert_same_rows(a: list[dict], b: list[dict]) -> None:
    """Same annotations (ids, strings, flags exactly; numbers to 1e-6 relative, NaN where NaN); wall times aside."""
    assert [r["annotation_id"] for r in a] == [r["annotation_id"] for r in b]
    for ra, rb in zip(a, b):
        for k, va in ra.items():
            vb = rb[k]
            if k == "seconds":
                continue
            if isinstance(va, float) or isinstance(vb, float):
                assert (math.isnan(va) and math.isnan(vb)) or va == pytest.approx(vb, rel=1e-6, abs=1e-9), (k, ra["annotation_id"])
            elif isinstance(va, list) and va and isinstance(va[0], float):
                np.testing.assert_allclose(va, vb, rtol=1e-6, atol=1e-9, err_msg=f"{k} {ra['annotation_id']}")
            else:
                assert va == vb, (k, ra["annotation_id"], va, vb)


def interrupt_after_shards(cmd, env, out, shards: int, timeout: float) -> tuple[int, str]:
    """Run a ``dataset build`` command, send SIGINT once ``shards`` shards are logged done; (exit code, stderr).

    The build starts with SIGINT's default action whatever this process inherited: a suite launched as a
    background job of a non-interactive shell (``cmd &``) ignores SIGINT, and its children would too."""
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    log = out / "done.log"
    deadline = time.time() + timeout
    while time.time() < deadline and not (log.exists() and log.read_text().count("\n") >= shards):
        time.sleep(0.2)
    assert proc.poll() is None, "the build ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=timeout)
    return proc.returncode, stderr
