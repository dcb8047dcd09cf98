"""How far the convex parts MuJoCo collides with lie inside the scanned surface (bench/RESULTS.md, "Refinement",
stop 8): per YCB object of the refinement's set, the scan's surface sampled (20,000 points) and each sample's signed
distance to the union of the object's convex decomposition (``ToolObject.convex_decomposition``, every plane kept).
Positive: the scan's surface is outside the parts there, so a finger resting on the parts is that deep in the scan.

    .venv/bin/python bench/bench_decomposition_fit.py [OBJECT_ID ...]
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import trimesh

from retarget.mapping import ConvexParts
from transfer.objects import load_object

YCB_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "objects" / "ycb"
OBJECTS = ("021_bleach_cleanser", "022_windex_bottle", "025_mug", "035_power_drill", "048_hammer",
           "044_flat_screwdriver")


def main() -> None:
    print("| object | decomposition | parts | scan surface outside the parts: median / p95 / max mm | share > 2 mm |")
    print("|---|---|---|---|---|")
    for oid in sys.argv[1:] or OBJECTS:
        obj = load_object(YCB_DIR / oid / "textured.obj")
        geom = obj.convex_decomposition()
        parts = ConvexParts.from_parts(geom.parts, max_faces=100_000, convex=True, box_planes=False)
        pts, _ = trimesh.sample.sample_surface(obj.mesh, 20_000, seed=0)
        sd = parts.signed_distance(pts)
        q = np.percentile(sd, [50, 95, 100]) * 1000
        print(f"| {oid} | {geom.method} | {len(geom.parts)} | {q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} | "
              f"{(sd > 0.002).mean():.3f} |", flush=True)


if __name__ == "__main__":
    main()
