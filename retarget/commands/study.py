"""Run the mapping-rule study: hands × rules × grasps, the paper's metrics, a table and plots.

Grasps come from a MANIFEST (.toml/.json, see retarget.study.grasps) or from one keypoints file given with
--keypoints (and --key, --frames, --object, --object-pose, --gravity-dir). Each grasp is mapped (free wrist,
object-aware unless --no-object-term), then validated (contacts, force closure, penetration, self-collision,
MuJoCo unless --no-mujoco). Writes OUT/grasps.csv, table.csv, table.md, study.json and study.png; --json prints
the table.

Example (the DexMV bottle grasp on SVH and Shadow):
  retarget study --hands schunk_svh shadow --rules A B C \\
      --keypoints ../shared/data/human/dexmv_relocate_mustard.npz --key keypoints_cam --frames 40:53 \\
      --object ../shared/data/human/dexmv_mustard_bottle_centered.obj \\
      --object-pose ../shared/data/human/dexmv_relocate_mustard.npz:mustard_pose_cam --gravity-dir=-object_z \\
      --out out/study
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import RetargetError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("manifest", nargs="?", help="grasp manifest (.toml/.json); or use --keypoints")
    p.add_argument("--hands", nargs="+", default=["schunk_svh", "shadow"], help="hands (default schunk_svh shadow)")
    p.add_argument("--rules", nargs="+", default=["A", "B", "C"], help="mapping rules (default A B C)")
    p.add_argument("--keypoints", help="one keypoints file instead of a manifest")
    p.add_argument("--refine", action="store_true",
                   help="refine each mapped grasp onto its object (closed-loop MuJoCo) before the checks")
    p.add_argument("--key", default="keypoints", help="with --keypoints: the array inside an .npz")
    p.add_argument("--frames", help="with --keypoints: START:STOP frames (default all)")
    p.add_argument("--object", help="with --keypoints: the object mesh")
    p.add_argument("--object-pose", help="with --keypoints: object pose file[.npz:KEY], one or one per frame")
    p.add_argument("--gravity-dir", default=None,
                   help="with --keypoints: 'GX,GY,GZ' or -object_z (default 0,0,-1)")
    p.add_argument("--no-object-term", action="store_true",
                   help="map the keypoints alone (no penetration penalty, no contact targets), as the paper does")
    p.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo checks")
    p.add_argument("--no-validate", action="store_true", help="only the mapping metrics (penetration, convergence)")
    p.add_argument("--wrist", default="free", choices=["fixed", "free"])
    p.add_argument("--scale", default="auto", help="human-to-robot scale: a number or 'auto'")
    p.add_argument("--out", default="out/study", help="output folder (default out/study)")
    p.add_argument("--no-plot", action="store_true", help="skip study.png")
    p.add_argument("--json", action="store_true", help="print the table as JSON")


def grasps_from_args(args: argparse.Namespace, what: str):
    """GraspInputs from a manifest or from --keypoints & co (one manifest entry)."""
    from ..study.grasps import expand_group, load_grasps  # deferred: numpy

    if args.manifest and args.keypoints:
        raise RetargetError(f"{what}: give a MANIFEST or --keypoints, not both")
    if args.manifest:
        return load_grasps(args.manifest)
    if not args.keypoints:
        raise RetargetError(f"{what}: give a MANIFEST (.toml/.json) or --keypoints FILE")
    entry = {"keypoints": args.keypoints, "key": args.key}
    for key, arg in (("frames", "frames"), ("object", "object"), ("T_world_object", "object_pose")):
        if getattr(args, arg):
            entry[key] = getattr(args, arg)
    if args.gravity_dir:
        g = args.gravity_dir
        if g != "-object_z":
            try:
                g = [float(v) for v in g.split(",")]
            except ValueError:
                raise RetargetError(f"--gravity-dir {g!r}: give GX,GY,GZ or -object_z") from None
        entry["gravity_dir"] = g
    return expand_group(entry, Path.cwd(), "--keypoints")


def run(args: argparse.Namespace) -> int:
    from ..study import PipelineOptions, run_study  # deferred: numpy

    grasps = grasps_from_args(args, "retarget study")
    try:
        scale = float(args.scale)
    except ValueError:
        scale = args.scale
    if scale != "auto" and not isinstance(scale, float):
        raise RetargetError(f"--scale must be a number or 'auto', got {args.scale!r}")
    opts = PipelineOptions(wrist=args.wrist, scale=scale, object_term=not args.no_object_term,
                           validate=not args.no_validate, mujoco=not args.no_mujoco, refine=args.refine)
    print(f"retarget study: {len(args.hands)} hands x {len(args.rules)} rules x {len(grasps)} grasps "
          "(the first grasp of each hand and rule compiles its problem once; cached afterwards)", file=sys.stderr)
    res = run_study(args.hands, args.rules, grasps, opts, progress=sys.stderr.isatty() or not args.json)
    paths = res.write(args.out, plot=not args.no_plot)
    if args.json:
        print(json.dumps({"table": list(res.table), "files": {k: str(v) for k, v in paths.items()}}))
    else:
        print(res.markdown())
        print("\nwrote " + ", ".join(str(p) for p in paths.values()))
    failed = [r for r in res.rows if r["status"] != "ok"]
    if failed:
        print(f"retarget study: {len(failed)} of {len(res.rows)} grasps failed (status/reason in grasps.csv)",
              file=sys.stderr)
    return 0
