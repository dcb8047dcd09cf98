"""The front door (`import retarget`): names, lazy loading, and the calls passing through to the stages."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import retarget
from conftest import shared_path


def test_import_retarget_is_light():
    code = "import sys, retarget; print(sorted(m for m in ('numpy', 'pinocchio', 'casadi', 'mujoco') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_public_name_resolves():
    for name in retarget.__all__:
        assert getattr(retarget, name) is not None, name
    assert set(retarget.__all__) <= set(dir(retarget))
    assert {"load_hand", "load_keypoints", "load_object", "map_keypoints", "refine", "validate", "transfer"} <= set(
        retarget.__all__)
    from retarget.refinement import RefinementResult
    from retarget.validation import GraspReport

    assert retarget.RefinementResult is RefinementResult and retarget.GraspReport is GraspReport
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        retarget.nope  # noqa: B018


@pytest.mark.shared
def test_map_keypoints_with_and_without_an_object():
    capture = shared_path("data", "human", "dexmv_relocate_mustard.npz")
    kp = retarget.load_keypoints(capture, key="keypoints_cam")
    mesh = shared_path("data", "human", "dexmv_mustard_bottle_centered.obj")
    bottle = retarget.load_object(mesh)
    T_cam_bottle = retarget.read_poses(capture, "mustard_pose_cam")
    hand = retarget.load_hand("inspire")
    free = retarget.map_keypoints(hand, kp.positions[46:49])
    assert isinstance(free, retarget.SequenceResult) and free.q.shape == (3, hand.n_joints)
    one = retarget.map_keypoints(hand, kp.positions[47], bottle, T_cam_bottle[47])
    assert one.q.shape == (1, hand.n_joints) and one.max_penetration is not None
    report = retarget.validate(hand, one.q[0], one.T_world_wrist[0], bottle, T_cam_bottle[47])
    by_path = retarget.validate(hand, one.q[0], one.T_world_wrist[0], mesh, T_cam_bottle[47])  # a mesh path loads
    assert isinstance(report, retarget.GraspReport) and np.isfinite(report.penetration.max_depth_m)
    assert by_path.penetration.max_depth_m == pytest.approx(report.penetration.max_depth_m)


def test_the_lazy_names_have_their_static_types():
    """Every name the front door loads on first use is imported under TYPE_CHECKING, so a type checker sees it."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(retarget.__file__).read_text(encoding="utf-8"))
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    typed = {a.asname or a.name for n in block.body if isinstance(n, ast.ImportFrom) for a in n.names}
    assert typed == set(retarget._LAZY)
