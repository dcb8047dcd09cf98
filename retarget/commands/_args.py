"""Argument readers shared by the subcommands."""
from __future__ import annotations

from pathlib import Path


def read_pose_arg(spec: str | None):
    """Poses (T,4,4) from ``FILE`` or ``FILE.npz:KEY`` (transfer.objects.read_poses: rotations projected)."""
    if not spec:
        return None
    from transfer.objects import read_poses

    path, key = spec, None
    if ":" in spec and not Path(spec).exists():
        path, key = spec.rsplit(":", 1)
    return read_poses(path, key)
