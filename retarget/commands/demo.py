"""Show a grasp: a human power grasp on a tool handle mapped onto every built-in hand, validated, pictured.

Needs no files. The human grasp is the project's parametric hand model closing around a cylindrical handle fitted
to it (retarget.study.handle). Each right built-in hand maps it with rules A, B and C (free wrist, on the keypoints
alone; --object-term keeps the handle out of the hand while mapping), then every grasp is validated: contacts,
force closure, penetration, self-collision and MuJoCo (disturbance, lift, gravity; skip with --no-mujoco). The table gives convergence,
keypoint error, penetration, force-closure margin and the MuJoCo result per hand and rule. Pictures (named in the
output): OUT/<hand>.png, the human grasp beside each rule's robot grasp, and OUT/<hand>_<rule>.html,
a 3-D viewer of the robot grasp with the human keypoints. OUT/summary.json holds every number.

Each mapped grasp is then refined onto the handle (retarget.refinement: contact refinement, closed-loop MuJoCo
execution with force feedback, re-seating the palm when the refined pose drops the handle; --no-refine validates
the mapped poses as mapped): the table's pose, penetration, force closure and MuJoCo verdict are the settled grasp's.

The first run compiles each hand's mapping kernels (seconds each; cached in ~/.cache/retarget).

Example:
  retarget demo                       # every built-in hand, rules A B C, pictures in out/demo
  retarget demo --hands shadow --rules C --json
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from hands.fileio import atomic_write, write_json

from ..errors import RetargetError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("--out", default="out/demo", help="folder for pictures and results (default out/demo)")
    p.add_argument("--hands", nargs="+", help="built-in hands (default: every right built-in hand)")
    p.add_argument("--rules", nargs="+", default=["A", "B", "C"], help="mapping rules (default A B C)")
    p.add_argument("--object-term", action="store_true",
                   help="keep the handle out of the hand while mapping (compiles a problem per hand and rule: "
                        "minutes each on the first run)")
    p.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo checks and renders")
    p.add_argument("--no-refine", action="store_true",
                   help="validate the mapped poses as mapped (default: each is refined onto the handle and executed "
                        "in MuJoCo, the settled grasp validated)")
    p.add_argument("--no-pictures", action="store_true", help="no PNG/HTML pictures")
    p.add_argument("--workers", type=int, default=2, help="processes, one hand each (default 2)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON (machine-readable)")


def _say(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def hand_picture(path: Path, hand_name: str, grasp, scenes: list, rows: list[dict]) -> Path:
    """OUT/<hand>.png: the human grasp on the handle, then each rule's robot grasp (the row's pose: the settled
    one when refined), drawn from the same viewpoint, with its numbers."""
    import numpy as np  # deferred: numpy
    from matplotlib.figure import Figure  # deferred: matplotlib (no pyplot: no backend switch, no global state)

    from ..viewer.figure import draw_scene  # deferred: numpy

    human = scenes[0]
    lo, hi = human.bounds()
    c, r = (lo + hi) / 2, float(np.max(hi - lo)) * 0.6
    fig = Figure(figsize=(3.2 * len(scenes), 3.5))
    for i, sc in enumerate(scenes):
        ax = fig.add_subplot(1, len(scenes), i + 1, projection="3d")
        draw_scene(ax, sc, center=c, radius=r)
        if i == 0:
            ax.set_title("human grasp (hand model)", fontsize=8)
            continue
        row = rows[i - 1]
        fc = "force closure" if row["force_closure"] else "no force closure"
        mj = {True: "MuJoCo holds", False: "MuJoCo drops", None: "MuJoCo n/a"}[row["mujoco_passed"]]
        ax.set_title(f"{hand_name} rule {row['rule']}: {'converged' if row['converged'] else 'NOT converged'}\n"
                     f"penetration {row['max_penetration_mm']:.1f} mm, {fc}, {mj}", fontsize=7)
    fig.tight_layout()

    with atomic_write(path) as f:
        fig.savefig(f, dpi=100, format="png")
    return path


def demo_hand(name: str, rules, opts, grasp, out: Path, pictures: bool) -> tuple[list[dict], list[Path]]:
    """One hand's rows (one per rule) and pictures. Runs in a worker process."""
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    from hands.robot import load_hand  # deferred: numpy, pinocchio, scipy

    from ..study.pipeline import GraspPipeline, pose_from_row  # deferred: numpy

    hand = load_hand(name)
    pipe = GraspPipeline(hand, opts)
    rows, files = [], []
    from ..viewer import Scene, grasp_scene, write_html  # deferred: numpy
    from ..viewer.scene import keypoint_layers, object_layer  # deferred: numpy

    obj = pipe.object(grasp)[0]
    scenes = [Scene("human", (object_layer(obj, grasp.T_world_object), *keypoint_layers(grasp.keypoints)))]
    for rule in rules:
        r = pipe.run(grasp, rule)
        rows.append(r)
        if pictures and all(v == v for v in r["q"]):  # NaN != NaN: no pose, no picture
            scene = grasp_scene(hand, r["q"], pose_from_row(r), obj, grasp.T_world_object, grasp.keypoints,
                                title=f"{name} rule {rule} on the handle")
            scenes.append(scene)
            files.append(write_html(scene, out / f"{name}_{rule}.html", up=[-g for g in grasp.gravity_dir]))
        elif pictures:
            scenes.append(scenes[0])
    if pictures:
        files.insert(0, hand_picture(out / f"{name}.png", name, grasp, scenes, rows))
    return rows, files


def run(args: argparse.Namespace) -> int:
    from hands.robot.builtin import BUILTIN_NAMES  # deferred: numpy, pinocchio, scipy

    from ..study.handle import handle_grasp  # deferred: numpy, casadi, scipy
    from ..study.pipeline import PipelineOptions  # deferred: numpy

    t0 = time.perf_counter()
    quiet = args.json
    names = args.hands or list(BUILTIN_NAMES)
    unknown = [h for h in names if h not in BUILTIN_NAMES]
    if unknown:
        raise RetargetError(f"unknown built-in hand(s) {', '.join(unknown)}; valid: {', '.join(BUILTIN_NAMES)}")
    from ..study.pipeline import check_setup  # deferred: numpy

    check_setup(names, args.rules)
    if args.workers < 1:
        raise RetargetError(f"--workers must be >= 1, got {args.workers}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _say("making the human grasp: the hand model's power grasp on a handle fitted to it", quiet)
    grasp = handle_grasp(out)
    opts = PipelineOptions(object_term=args.object_term, mujoco=not args.no_mujoco,
                           refine=not (args.no_refine or args.no_mujoco))
    checks = "contacts, force closure, penetration" + (", MuJoCo" if opts.mujoco else "")
    step = "refining it onto the handle (closed-loop MuJoCo) and " if opts.refine else ""
    _say(f"mapping it with rules {' '.join(args.rules)} onto {', '.join(names)}, {step}checking each grasp ({checks}) "
         f"on {min(args.workers, len(names))} process(es)", quiet)
    results: dict[str, tuple] = {}
    if args.workers == 1 or len(names) == 1:
        for name in names:
            results[name] = demo_hand(name, args.rules, opts, grasp, out, not args.no_pictures)
            _say(f"  {name} done ({time.perf_counter() - t0:.0f} s)", quiet)
    else:
        import multiprocessing as mp  # deferred: multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed  # deferred: concurrent

        with ProcessPoolExecutor(min(args.workers, len(names)), mp_context=mp.get_context("spawn")) as pool:
            futs = {pool.submit(demo_hand, n, args.rules, opts, grasp, out, not args.no_pictures): n for n in names}
            for fut in as_completed(futs):
                results[futs[fut]] = fut.result()
                _say(f"  {futs[fut]} done ({time.perf_counter() - t0:.0f} s)", quiet)
    rows = [r for n in names for r in results[n][0]]
    pictures = [p for n in names for p in results[n][1]]

    write_json(out / "summary.json", rows, indent=1, default=str)
    if args.json:
        print(json.dumps({"rows": rows, "pictures": [str(p) for p in pictures], "seconds": time.perf_counter() - t0}))
        return 0
    print(f"human power grasp on a {2 * _radius(grasp) * 1e3:.0f} mm handle -> {', '.join(names)}; results in {out}/")
    print(f"{'hand':<11} {'rule':<4} {'conv':<5} {'err mm':>6} {'refined':<9} {'tips mm':>7} {'pen mm':>6} "
          f"{'hull mm':>7} {'FC':<5} {'margin':>7} {'MuJoCo':<7} {'passed':<6} reason")
    for r in rows:
        mj = {True: "holds", False: "drops", None: "n/a"}[r["mujoco_passed"]]
        ref = r.get("refine_status", "-") if r["refined"] else "-"
        tips = r.get("refine_tip_displacement_mm", float("nan")) if r["refined"] else float("nan")
        why = r["reason"] or (f"refine: {r.get('refine_strategy')}" if r["refined"] else "")
        print(f"{r['hand']:<11} {r['rule']:<4} {str(r['converged']):<5} {r['keypoint_error_mm']:>6.1f} {ref:<9} "
              f"{tips:>7.1f} {r['max_penetration_mm']:>6.1f} {r['hull_penetration_mm']:>7.1f} "
              f"{str(r['force_closure']):<5} {r['fc_margin']:>7.4f} {mj:<7} {str(r['passed']):<6} {why}")
    if pictures:
        print("pictures:\n  " + "\n  ".join(str(p) for p in pictures))
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


def _radius(grasp) -> float:
    import numpy as np  # deferred: numpy

    from transfer.objects import load_object  # deferred: numpy, trimesh, casadi

    v = np.asarray(load_object(grasp.object_path).mesh.vertices)
    return float(np.linalg.norm(v[:, :2], axis=1).max())
