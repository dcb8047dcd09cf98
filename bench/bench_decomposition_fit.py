"""How far the convex parts MuJoCo collides with lie inside the scanned surface (bench/RESULTS.md, "Refinement",
stops 8 and 9): per YCB object of the refinement's set, the scan's surface sampled (20,000 points) and each sample's
signed distance to the union of the object's convex decomposition (``ToolObject.convex_decomposition``: the shipped
V-HACD parts grown to contain the scan, ``transfer.parts.cover_surface``; every plane kept), and the same for the
shipped parts as they are (``convex_decomposition(collision=collision_vhacd.stl)``). Positive: the scan's surface is
outside the parts there, so a finger resting on the parts is that deep in the scan.

    .venv/bin/python bench/bench_decomposition_fit.py [OBJECT_ID ...]
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

from retarget.mapping import ConvexParts
from transfer.objects import load_object
from transfer.parts import convex_decomposition

YCB_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "objects" / "ycb"
OBJECTS = ("021_bleach_cleanser", "022_windex_bottle", "025_mug", "035_power_drill", "048_hammer",
           "044_flat_screwdriver")


def _outside_mm(parts, pts) -> np.ndarray:
    sd = ConvexParts.from_parts(parts, max_faces=100_000, convex=True, box_planes=False).signed_distance(pts)
    return sd * 1000


def main() -> None:
    print("| object | decomposition | parts | grown by mm | scan surface outside the parts: median / p95 / max mm "
          "| share > 2 mm | shipped parts as they are: median / p95 / max mm |")
    print("|---|---|---|---|---|---|---|")
    for oid in sys.argv[1:] or OBJECTS:
        obj = load_object(YCB_DIR / oid / "textured.obj")
        geom = obj.convex_decomposition()
        pts, _ = trimesh.sample.sample_surface(obj.mesh, 20_000, seed=0)
        sd = _outside_mm(geom.parts, pts)
        q = np.percentile(sd, [50, 95, 100])
        shipped = YCB_DIR / oid / "collision_vhacd.stl"
        r = np.percentile(_outside_mm(convex_decomposition(collision=shipped).parts, pts), [50, 95, 100])
        print(f"| {oid} | {geom.method} | {len(geom.parts)} | {1000 * geom.grown_m:.2f} | {q[0]:.2f} / {q[1]:.2f} / "
              f"{q[2]:.2f} | {(sd > 2).mean():.3f} | {r[0]:.2f} / {r[1]:.2f} / {r[2]:.2f} |", flush=True)


if __name__ == "__main__":
    main()
