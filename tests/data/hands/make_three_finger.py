"""Writes the two three-finger test hands (URDFs with primitive collision geometry) beside this script.

    .venv/bin/python tests/data/hands/make_three_finger.py

- ``tri_centre``: two fingers (index, middle) on top of a box palm and a thumb on the palm's centre line, on its
  palmar face, that points back at the wrist when open and swings out of the palm to oppose the fingers.
- ``claw3``: a three-way symmetric claw: three identical fingers 120° apart around a cylindrical palm, each
  closing towards the palm's axis ("thumb" is the one on the palmar side).

Root axes are the human wrist frame's (x palmar, y radial, z distal) so the descriptions need no rotation. Every
joint's model range allows 0.3–0.5 rad of bending backwards (as many vendor models do); the descriptions narrow
it with ``[joint_ranges]`` / ``[flexion]``. The URDFs are committed; rerun this only to change them.
"""
from __future__ import annotations

import math
from pathlib import Path

HERE = Path(__file__).resolve().parent
RADIUS = 0.008  # finger link radius (m)


def _link(name: str, length: float | None = None, *, box=None, cyl=None, origin=(0.0, 0.0, 0.0)) -> str:
    geo = ""
    if length is not None:
        geo = (f'<collision><origin xyz="0 0 {length / 2:.5f}"/><geometry><cylinder radius="{RADIUS}" '
               f'length="{length:.5f}"/></geometry></collision>'
               f'<visual><origin xyz="0 0 {length / 2:.5f}"/><geometry><cylinder radius="{RADIUS}" '
               f'length="{length:.5f}"/></geometry></visual>')
    elif box is not None:
        o = " ".join(f"{v:.5f}" for v in origin)
        s = " ".join(f"{v:.5f}" for v in box)
        geo = (f'<collision><origin xyz="{o}"/><geometry><box size="{s}"/></geometry></collision>'
               f'<visual><origin xyz="{o}"/><geometry><box size="{s}"/></geometry></visual>')
    elif cyl is not None:
        o = " ".join(f"{v:.5f}" for v in origin)
        geo = (f'<collision><origin xyz="{o}"/><geometry><cylinder radius="{cyl[0]:.5f}" length="{cyl[1]:.5f}"/>'
               f'</geometry></collision><visual><origin xyz="{o}"/><geometry><cylinder radius="{cyl[0]:.5f}" '
               f'length="{cyl[1]:.5f}"/></geometry></visual>')
    inertial = ('<inertial><mass value="0.02"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" '
                'iyz="0"/></inertial>')
    return f'  <link name="{name}">{inertial}{geo}</link>\n'


def _joint(name, parent, child, xyz, axis=None, limits=None, rpy=(0.0, 0.0, 0.0)) -> str:
    kind = "fixed" if axis is None else "revolute"
    s = f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
    s += f'<origin xyz="{" ".join(f"{v:.5f}" for v in xyz)}" rpy="{" ".join(f"{v:.6f}" for v in rpy)}"/>'
    if axis is not None:
        s += f'<axis xyz="{" ".join(f"{v:.6f}" for v in axis)}"/>'
        s += f'<limit lower="{limits[0]}" upper="{limits[1]}" effort="1" velocity="1"/>'
    return s + "</joint>\n"


def _finger(name: str, parent: str, base, axes, lengths, limits, rpy=(0.0, 0.0, 0.0)) -> str:
    """A chain of joints (axes[k], limits[k]); link k's frame sits at joint k (``{name}_link{k}``; a zero length
    is a joint at the same place, e.g. abduction before flexion), the tip frame at the end."""
    out, prev, offset = "", parent, base
    for k, (a, L, lim) in enumerate(zip(axes, lengths, limits)):
        link = f"{name}_link{k}"
        out += _link(link, L if L > 0 else None)
        out += _joint(f"{name}_j{k}", prev, link, offset, a, lim, rpy if k == 0 else (0.0, 0.0, 0.0))
        prev, offset = link, (0.0, 0.0, L)
    out += _link(f"{name}_tip")
    out += _joint(f"{name}_tip_joint", prev, f"{name}_tip", offset)
    return out


ABDUCTION = (-0.35, 0.35)


def tri_centre() -> str:
    s = '<?xml version="1.0"?>\n<robot name="tri_centre_right">\n'
    s += _link("base", box=(0.03, 0.07, 0.09), origin=(0.0, 0.0, 0.045))
    # index (radial) and middle on top of the palm: abduction about x, then three flexion joints towards +x
    # (palmar) about +y
    flex = (-0.4, 1.6)
    for name, y in (("index", 0.02), ("middle", -0.02)):
        s += _finger(name, "base", (0.0, y, 0.09), [(1, 0, 0)] + [(0, 1, 0)] * 3, (0.0, 0.045, 0.03, 0.025),
                     (ABDUCTION, flex, flex, flex))
    # the thumb: on the centre line (y = 0) of the palmar face, pointing back at the wrist (-z) when open (its
    # frame is turned by pi about y, so its links extend along -z and its x is the root's -x); j0 turns its
    # swing plane about the palm normal, j1..j3 swing it out of the palm (+x) and up towards the fingertips.
    s += _finger("thumb", "base", (0.024, 0.0, 0.05), [(1, 0, 0)] + [(0, -1, 0)] * 3, (0.0, 0.03, 0.035, 0.03),
                 ((-0.8, 0.8), (-0.4, 2.8), (-0.4, 1.6), (-0.4, 1.6)), rpy=(0.0, math.pi, 0.0))
    return s + "</robot>\n"


def claw3() -> str:
    s = '<?xml version="1.0"?>\n<robot name="claw3_right">\n'
    s += _link("base", cyl=(0.035, 0.06), origin=(0.0, 0.0, 0.03))
    r = 0.026
    for name, deg in (("thumb", 0.0), ("index", 120.0), ("middle", 240.0)):
        a = math.radians(deg)
        u = (math.cos(a), math.sin(a))
        # j0 swings the finger sideways (about its radial direction u, ±0.6 rad: with ±0.35 the human thumb tip
        # is out of reach in 3 % of the MediaPipe frames); j1..j3 flex about u x z: a positive angle moves the
        # tip towards the palm's axis (-u)
        flex_axis = (u[1], -u[0], 0.0)
        s += _finger(name, "base", (r * u[0], r * u[1], 0.06), [(u[0], u[1], 0.0)] + [flex_axis] * 3,
                     (0.0, 0.04, 0.035, 0.03), ((-0.6, 0.6), (-0.5, 1.5), (-0.5, 1.5), (-0.5, 1.5)))
    return s + "</robot>\n"


if __name__ == "__main__":
    (HERE / "tri_centre_right.urdf").write_text(tri_centre())
    (HERE / "claw3_right.urdf").write_text(claw3())
    print("wrote", HERE / "tri_centre_right.urdf", HERE / "claw3_right.urdf")
