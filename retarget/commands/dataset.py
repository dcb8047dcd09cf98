"""Build and read annotation datasets: human grasps mapped onto several hands, every grasp validated, Parquet.

  build MANIFEST --hands H... --out DIR   map + validate every grasp of the manifest on each hand (and --rules),
                                          as Parquet shards in DIR/shards (schema: retarget.dataset.schema);
                                          split by object 8.5:1.5. Rerunning the same command resumes an
                                          interrupted build. --engine ray runs the shards on Ray (RAY_ADDRESS
                                          for a cluster; pip install 'retarget[ray]').
  info DIR                                counts: annotations, failed, per hand / rule / split / object
  show DIR [--limit N] [--hand H] [--status ok|failed]   the rows, one line each (--json: JSON lines)

Example:
  retarget dataset build grasps.toml --hands schunk_svh shadow inspire --out out/ufg --workers 2
  retarget dataset info out/ufg
  retarget dataset show out/ufg --status failed --limit 5
Exit codes: 0 done, 1 bad input, 130 interrupted (rerun the same command to resume).
"""
from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="build or resume a dataset")
    b.add_argument("manifest", help="grasp manifest (.toml/.json; see retarget.study.grasps)")
    b.add_argument("--hands", nargs="+", required=True, help="robot hands (registered names)")
    b.add_argument("--rules", nargs="+", default=["C"], help="mapping rules (default C)")
    b.add_argument("--out", required=True, help="dataset folder (created; resumed when it exists)")
    b.add_argument("--engine", default="local", choices=["local", "ray"])
    b.add_argument("--workers", type=int, default=2, help="worker processes (local) or Ray CPUs (default 2)")
    b.add_argument("--shard-size", type=int, default=16, help="grasps per shard (default 16)")
    b.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo checks")
    b.add_argument("--no-validate", action="store_true", help="mapping and hull penetration only")
    b.add_argument("--mapping-only", action="store_true", help="no checks at all: the mapping's rows alone")
    b.add_argument("--no-object-term", action="store_true",
                   help="map the keypoints alone (no object penalty: no per-object compile of the problem)")
    b.add_argument("--refine", action="store_true",
                   help="refine every mapped grasp onto its object (closed-loop MuJoCo): rows hold the settled "
                        "annotation and the refine_* columns")
    b.add_argument("--json", action="store_true", help="print the build report as JSON")
    i = sub.add_parser("info", help="counts of a dataset")
    i.add_argument("dir")
    i.add_argument("--json", action="store_true")
    s = sub.add_parser("show", help="rows of a dataset")
    s.add_argument("dir")
    s.add_argument("--limit", type=int, default=20)
    s.add_argument("--hand")
    s.add_argument("--status", choices=["ok", "failed"])
    s.add_argument("--json", action="store_true", help="JSON lines, every column")


def run(args: argparse.Namespace) -> int:
    return {"build": _build, "info": _info, "show": _show}[args.action](args)


def _build(args) -> int:
    from ..dataset import build_dataset  # deferred: numpy
    from ..study import PipelineOptions  # deferred: numpy

    opts = PipelineOptions(mujoco=not args.no_mujoco, validate=not (args.no_validate or args.mapping_only),
                           hull=not args.mapping_only,
                           object_term=not args.no_object_term, refine=args.refine)
    rep = build_dataset(args.manifest, args.hands, args.out, rules=args.rules, engine=args.engine,
                        workers=args.workers, options=opts, shard_size=args.shard_size, progress=True)
    if args.json:
        print(json.dumps(rep.to_dict()))
    else:
        state = "complete" if rep.complete else "INTERRUPTED" if rep.interrupted else "incomplete"
        print(f"{rep.out}: {state}: {rep.annotations} annotations ({rep.failed} failed) in "
              f"{rep.skipped + rep.built}/{rep.tasks} shards; built {rep.built} in {rep.seconds:.1f} s")
    if rep.interrupted:
        print("retarget dataset: interrupted; rerun the same command to resume", file=sys.stderr)
        return 130
    return 0


def _info(args) -> int:
    from ..dataset import info  # deferred: numpy

    d = info(args.dir)
    if args.json:
        print(json.dumps(d))
        return 0
    print(f"{args.dir}: {d['annotations']} annotations, {d['passed']} passed every check, "
          f"{d['shards']}/{d['tasks']} shards{'' if d['complete'] else ' (incomplete: rerun build to resume)'}")
    for k in ("hand", "rule", "split", "status", "category", "object"):
        print(f"  {k:<9} " + ", ".join(f"{n}: {c}" for n, c in sorted(d[f'by_{k}'].items())))
    return 0


def _show(args) -> int:
    import pyarrow.dataset as ds  # deferred: pyarrow

    from ..dataset import read_annotations  # deferred: numpy

    f = None
    for col in ("hand", "status"):
        v = getattr(args, col)
        if v:
            e = ds.field(col) == v
            f = e if f is None else f & e
    t = read_annotations(args.dir, filter_expr=f).slice(0, max(args.limit, 0))
    for r in t.to_pylist():
        if args.json:
            print(json.dumps(r))
        else:
            print(f"{r['annotation_id']:<40} {r['split']:<5} {r['status']:<6} conv {r['converged']!s:<5} "
                  f"err {r['keypoint_error_mm']:6.2f} mm  hull pen {r['hull_penetration_mm']:6.2f} mm  "
                  f"fc {r['force_closure']!s:<5} mujoco {r['mujoco_passed']!s:<5} {r['reason']}")
    return 0
