"""How well the built-in hands' primitives cover the vendor geometry, per hand (needs ../shared).

    .venv/bin/python bench/builtin_hands_coverage.py

For each hand: primitives by kind (vendor-carried / fitted), the vendor collision-mesh vertices inside and within
3 mm of the link's primitives, the fitted primitives' volume over their mesh's convex hull, and, for scale, the
same coverage of the vendor *visual* meshes (which the vendor's own collision geometry does not fully cover
either). All in the link frame of the table, so no kinematics are involved.
"""
from __future__ import annotations

import sys
import time
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import numpy as np
import trimesh

from hands.robot.builtin import BUILTIN_NAMES, table
from hands.robot.builtin.extract import _floats, _origin, mesh_vertices
from hands.robot.builtin.primitives import signed_distance
from hands.robot.urdf import resolve_mesh_path

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "hands"
NEAR = 0.003  # metres


def link_meshes(urdf: Path, kind: str):
    """(link, mesh name, vertices in the link frame) of every <kind> mesh of the URDF."""
    root = ET.parse(urdf).getroot()
    for link in root.findall("link"):
        for el in link.findall(kind):
            g = el.find("geometry/mesh")
            if g is None:
                continue
            path = next(c for c in resolve_mesh_path(g.get("filename"), urdf.parent, [urdf.parent]) if c.is_file())
            xyz, rpy = _origin(el, link.get("name"))
            scale = _floats(g.get("scale"), 3, (1.0, 1.0, 1.0), "scale")
            yield link.get("name"), path.name, mesh_vertices(path, scale, xyz, rpy)


def main() -> int:
    if not SHARED.is_dir():
        print(f"needs the vendor URDFs in {SHARED}")
        return 1
    print(f"{'hand':11s} {'primitives (vendor+fitted): kinds':46s} {'collision-mesh vertices':>24s} "
          f"{'fit vol/hull':>13s} {'visual-mesh vertices':>22s}")
    print(f"{'':11s} {'':46s} {'inside':>11s} {'<=3 mm':>12s} {'min-max':>13s} {'inside':>10s} {'<=3 mm':>11s}")
    for name in BUILTIN_NAMES:
        t0 = time.perf_counter()
        tab = table(name)
        prims = {l.name: list(l.collision) for l in tab.links}
        kinds = Counter(p.kind for ps in prims.values() for p in ps)
        n_vendor = sum(p.note == "vendor" for ps in prims.values() for p in ps)
        urdf = SHARED / name / f"{name}_hand_right.urdf"
        cov = {}
        ratios = []
        for kind in ("collision", "visual"):
            sd = []
            for link, mesh, v in link_meshes(urdf, kind):
                sd.append(signed_distance(v, prims[link]))
                if kind == "collision":
                    fitted = [p for p in prims[link] if p.note.endswith(mesh)]
                    ratios += [p.volume / trimesh.convex.convex_hull(v).volume for p in fitted]
            sd = np.concatenate(sd) if sd else np.zeros(0)
            cov[kind] = (np.mean(sd <= 1e-6) if len(sd) else np.nan, np.mean(sd <= NEAR) if len(sd) else np.nan,
                         len(sd))
        kind_text = ", ".join(f"{k} {n}" for k, n in sorted(kinds.items()))
        total = sum(kinds.values())
        print(f"{name:11s} {f'{total} ({n_vendor}+{total - n_vendor}): {kind_text}':46s} "
              f"{100 * cov['collision'][0]:10.1f}% {100 * cov['collision'][1]:11.1f}% "
              f"{min(ratios):6.2f}-{max(ratios):4.2f}x "
              f"{100 * cov['visual'][0]:9.1f}% {100 * cov['visual'][1]:10.1f}%   "
              f"({cov['collision'][2]} / {cov['visual'][2]} vertices, {time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
