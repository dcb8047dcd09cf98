"""Helpers shared by the tests/test_robot_*.py files (not a test module)."""
from __future__ import annotations

import numpy as np

VENDOR_URDFS = {
    "schunk_svh": "schunk_svh/schunk_svh_hand_right.urdf",
    "shadow": "shadow/shadow_hand_right.urdf",
    "inspire": "inspire/inspire_hand_right.urdf",
    "allegro": "allegro/allegro_hand_right.urdf",
    "leap": "leap/leap_hand_right.urdf",
}
VENDOR_MJCFS = {
    "menagerie_shadow": "shadow_hand/right_hand.xml",
    "menagerie_allegro": "wonik_allegro/right_hand.xml",
}


def support(geometry, d_local: np.ndarray) -> float:
    """max over the shape of x · d (d in the geometry's frame): the shape's extent along d."""
    import coal

    d = np.asarray(d_local, float)
    if isinstance(geometry, coal.Sphere):
        return geometry.radius * np.linalg.norm(d)
    if isinstance(geometry, coal.Capsule):
        return geometry.halfLength * abs(d[2]) + geometry.radius * np.linalg.norm(d)
    if isinstance(geometry, coal.Cylinder):
        return geometry.halfLength * abs(d[2]) + geometry.radius * np.linalg.norm(d[:2])
    if isinstance(geometry, coal.Box):
        return float(np.abs(d) @ np.asarray(geometry.halfSide))
    if isinstance(geometry, coal.Ellipsoid):
        return float(np.linalg.norm(np.asarray(geometry.radii) * d))
    V = np.asarray(geometry.vertices())
    return float((V @ d).max())


def tip_extent(hand, q, frame: str, offset=(0.0, 0.0, 0.0)) -> tuple[float, float, np.ndarray]:
    """(extent along d of the collision geometry on the frame's link, point · d, d), world coordinates.

    The point is the frame origin moved by ``offset``; d = unit(point − origin of the last joint moving the
    frame): the finger's distal direction.
    """
    import pinocchio as pin

    fid = hand.frame_id(frame)
    jid = hand.model.frames[fid].parentJoint
    T = hand.fk(q, [frame])[0]
    p = T[:3, :3] @ np.asarray(offset, float) + T[:3, 3]
    pin.forwardKinematics(hand.model, hand.data, q)
    d = p - hand.data.oMi[jid].translation
    d /= np.linalg.norm(d)
    pin.updateGeometryPlacements(hand.model, hand.data, hand.collision_model, hand.collision_data, q)
    ext = -np.inf
    for g, M in zip(hand.collision_model.geometryObjects, hand.collision_data.oMg):
        if g.parentJoint != jid:
            continue
        ext = max(ext, support(g.geometry, M.rotation.T @ d) + M.translation @ d)
    return ext, float(p @ d), d


def three_finger_urdf() -> str:
    """A small synthetic 3-finger hand (thumb, index, middle), box/capsule geometry, one mimic joint.

    Root "palm" (fingers along +z, palm normal +x, thumb on +y); each finger: base joint about y (flexion),
    a second joint about y; the middle finger's second joint mimics its first (0.8·q).
    """
    def finger(name, xyz, rpy="0 0 0", mimic=""):
        return f"""
  <link name="{name}_proximal"><collision><origin xyz="0 0 0.02"/><geometry><box size="0.015 0.015 0.04"/></geometry></collision></link>
  <link name="{name}_distal"><collision><origin xyz="0 0 0.015"/><geometry><box size="0.014 0.014 0.03"/></geometry></collision></link>
  <link name="{name}_tip"/>
  <joint name="{name}_j1" type="revolute"><parent link="palm"/><child link="{name}_proximal"/>
    <origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 1 0"/><limit lower="-0.2" upper="1.6" effort="1" velocity="1"/></joint>
  <joint name="{name}_j2" type="revolute"><parent link="{name}_proximal"/><child link="{name}_distal"/>
    <origin xyz="0 0 0.04"/><axis xyz="0 1 0"/><limit lower="0" upper="1.7" effort="1" velocity="1"/>{mimic}</joint>
  <joint name="{name}_tip_joint" type="fixed"><parent link="{name}_distal"/><child link="{name}_tip"/>
    <origin xyz="0 0 0.03"/></joint>"""

    return f"""<?xml version="1.0"?>
<robot name="three_finger_right">
  <link name="palm"><collision><origin xyz="0 0 0.04"/><geometry><box size="0.02 0.08 0.08"/></geometry></collision></link>
  {finger("thumb", "0.02 0.045 0.02", "-1.2 0 0")}
  {finger("index", "0 0.02 0.09")}
  {finger("middle", "0 -0.02 0.09", mimic='<mimic joint="middle_j1" multiplier="0.8" offset="0.0"/>')}
</robot>
"""


THREE_FINGER_TOML = """
name = "three"
side = "right"
urdf = "three.urdf"

[wrist]
frame = "palm"
rotation_wxyz = [1.0, 0.0, 0.0, 0.0]

[keypoints]
thumb_mcp = "thumb_distal"
thumb_tip = { frame = "thumb_tip", offset = [0.0, 0.0, 0.004] }
index_mcp = "index_proximal"
index_pip = "index_distal"
index_tip = { frame = "index_tip", offset = [0.0, 0.0, 0.004] }
middle_mcp = "middle_proximal"
middle_pip = "middle_distal"
middle_tip = "middle_tip"

[fingers]
thumb = ["thumb_j1", "thumb_j2"]
index = ["index_j1", "index_j2"]
middle = ["middle_j1", "middle_j2"]

[[actuators]]
name = "index_flex"
joints = ["index_j1", "index_j2"]
coefficients = [1.0, 0.5]

[rules.pinch]
keypoints = ["thumb_tip", "index_tip"]
weights = [1.0, 2.0]
"""


def write_three_finger(tmp_path, toml: str = THREE_FINGER_TOML):
    """Write three.urdf and three.toml into tmp_path; returns the TOML path."""
    (tmp_path / "three.urdf").write_text(three_finger_urdf())
    p = tmp_path / "three.toml"
    p.write_text(toml)
    return p
