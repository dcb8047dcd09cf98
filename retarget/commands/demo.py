"""Show a grasp: a human power grasp on a tool handle mapped onto every built-in hand, validated, pictured.

Needs no files. The human grasp is the project's parametric hand model closing around a cylindrical handle fitted
to it (retarget.study.handle). Each right built-in hand maps it with rules A, B and C (free wrist, on the keypoints
alone; --object-term keeps the handle out of the hand while mapping), then every grasp is validated: contacts,
force closure, penetration, self-collision and MuJoCo (disturbance, lift, gravity; skip with --no-mujoco). The table gives convergence,
keypoint error, penetration, force-closure margin and the MuJoCo result per hand and rule. Pictures (named in the
output): OUT/<hand>.png, the human grasp beside each rule's robot grasp (MuJoCo renders), and OUT/<hand>_<rule>.html,
a 3-D viewer of the robot grasp with the human keypoints. OUT/summary.json holds every number.

The first run compiles each hand's and rule's mapping problem (seconds each; cached in ~/.cache/retarget; with
--object-term minutes each). The mapping aims at the human keypoints only, so a robot hand larger than the human's
can go into the handle: the table says so (penetration, passed); closing the hand onto the tool is refinement's job.

Example:
  retarget demo                       # every built-in hand, rules A B C, pictures in out/demo
  retarget demo --hands shadow --rules C --json
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("--out", default="out/demo", help="folder for pictures and results (default out/demo)")
    p.add_argument("--hands", nargs="+", help="built-in hands (default: every right built-in hand)")
    p.add_argument("--rules", nargs="+", default=["A", "B", "C"], help="mapping rules (default A B C)")
    p.add_argument("--object-term", action="store_true",
                   help="keep the handle out of the hand while mapping (compiles a problem per hand and rule: "
                        "minutes each on the first run)")
    p.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo checks and renders")
    p.add_argument("--no-pictures", action="store_true", help="no PNG/HTML pictures")
    p.add_argument("--workers", type=int, default=2, help="processes, one hand each (default 2)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON (machine-readable)")


def _say(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def human_axes(ax, grasp, obj) -> None:
    """The human keypoints, bones and the handle's wireframe on a matplotlib 3-D axis."""
    import numpy as np

    from ..viewer.scene import BONES

    k = grasp.keypoints
    T = grasp.T_world_object
    V = np.asarray(obj.mesh.vertices) @ T[:3, :3].T + T[:3, 3]
    ax.plot_trisurf(V[:, 0], V[:, 1], V[:, 2], triangles=obj.mesh.faces, color=(0.55, 0.65, 0.8), alpha=0.35,
                    linewidth=0)
    for a, b in BONES:
        ax.plot(*k[[a, b]].T, color=(0.15, 0.6, 0.25), lw=2)
    ax.scatter(*k.T, color=(0.1, 0.45, 0.2), s=8)
    c, r = V.mean(0), np.ptp(np.vstack([V, k]), axis=0).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r), ax.set_ylim(c[1] - r, c[1] + r), ax.set_zlim(c[2] - r, c[2] + r)
    ax.view_init(elev=20, azim=-60)
    ax.set_axis_off()
    ax.set_title("human grasp (hand model)", fontsize=9)


def hand_picture(path: Path, hand_name: str, grasp, obj, rows: list[dict]) -> Path:
    """OUT/<hand>.png: the human grasp, then each rule's MuJoCo render of the grasped hand with its numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    fig = plt.figure(figsize=(3.3 * (1 + len(rows)), 3.6))
    human_axes(fig.add_subplot(1, 1 + len(rows), 1, projection="3d"), grasp, obj)
    for i, r in enumerate(rows):
        ax = fig.add_subplot(1, 1 + len(rows), i + 2)
        png = Path(f"{r.get('render_prefix', '')}_grasped.png")
        if r.get("render_prefix") and png.exists():
            ax.imshow(Image.open(png))
        else:
            ax.text(0.5, 0.5, "no render\n" + (r["reason"] or "MuJoCo skipped"), ha="center", va="center",
                    fontsize=7, wrap=True)
        ax.set_axis_off()
        fc = "FC" if r["force_closure"] else "no FC"
        mj = {True: "MuJoCo holds", False: "MuJoCo drops", None: "MuJoCo n/a"}[r["mujoco_passed"]]
        ax.set_title(f"{hand_name} rule {r['rule']}: {'conv' if r['converged'] else 'NOT conv'}, "
                     f"pen {r['max_penetration_mm']:.1f} mm\n{fc}, {mj}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def demo_hand(name: str, rules, opts, grasp, out: Path, pictures: bool) -> tuple[list[dict], list[Path]]:
    """One hand's rows (one per rule) and pictures. Runs in a worker process."""
    import os

    os.environ.setdefault("MUJOCO_GL", "osmesa")
    from hands.robot import load_hand

    from ..study.pipeline import GraspPipeline, pose_from_row

    hand = load_hand(name)
    pipe = GraspPipeline(hand, opts)
    rows, files = [], []
    for rule in rules:
        r = pipe.run(grasp, rule)
        rows.append(r)
        if pictures and all(v == v for v in r["q"]):  # NaN != NaN: no pose, no viewer
            from ..viewer import grasp_scene, write_html

            scene = grasp_scene(hand, r["q"], pose_from_row(r), pipe.object(grasp)[0], grasp.T_world_object,
                                grasp.keypoints, title=f"{name} rule {rule} on the handle")
            files.append(write_html(scene, out / f"{name}_{rule}.html", up=[-g for g in grasp.gravity_dir]))
    if pictures:
        files.insert(0, hand_picture(out / f"{name}.png", name, grasp, pipe.object(grasp)[0], rows))
    return rows, files


def run(args: argparse.Namespace) -> int:
    from hands.robot.builtin import BUILTIN_NAMES

    from ..errors import RetargetError
    from ..study.handle import handle_grasp
    from ..study.pipeline import PipelineOptions

    t0 = time.perf_counter()
    quiet = args.json
    names = args.hands or list(BUILTIN_NAMES)
    unknown = [h for h in names if h not in BUILTIN_NAMES]
    if unknown:
        raise RetargetError(f"unknown built-in hand(s) {', '.join(unknown)}; valid: {', '.join(BUILTIN_NAMES)}")
    if args.workers < 1:
        raise RetargetError(f"--workers must be >= 1, got {args.workers}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _say("making the human grasp: the hand model's power grasp on a handle fitted to it", quiet)
    grasp = handle_grasp(out)
    opts = PipelineOptions(object_term=args.object_term, mujoco=not args.no_mujoco,
                           render_dir=None if args.no_pictures or args.no_mujoco else str(out / "renders"))
    checks = "contacts, force closure, penetration" + (", MuJoCo" if opts.mujoco else "")
    _say(f"mapping it with rules {' '.join(args.rules)} onto {', '.join(names)} and checking each grasp ({checks}) "
         f"on {min(args.workers, len(names))} process(es)", quiet)
    results: dict[str, tuple] = {}
    if args.workers == 1 or len(names) == 1:
        for name in names:
            results[name] = demo_hand(name, args.rules, opts, grasp, out, not args.no_pictures)
            _say(f"  {name} done ({time.perf_counter() - t0:.0f} s)", quiet)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(min(args.workers, len(names)), mp_context=mp.get_context("spawn")) as pool:
            futs = {pool.submit(demo_hand, n, args.rules, opts, grasp, out, not args.no_pictures): n for n in names}
            for fut in as_completed(futs):
                results[futs[fut]] = fut.result()
                _say(f"  {futs[fut]} done ({time.perf_counter() - t0:.0f} s)", quiet)
    rows = [r for n in names for r in results[n][0]]
    pictures = [p for n in names for p in results[n][1]]
    (out / "summary.json").write_text(json.dumps(rows, indent=1, default=str))
    if args.json:
        print(json.dumps({"rows": rows, "pictures": [str(p) for p in pictures], "seconds": time.perf_counter() - t0}))
        return 0
    print(f"human power grasp on a {2 * _radius(grasp) * 1e3:.0f} mm handle -> {', '.join(names)}; results in {out}/")
    print(f"{'hand':<11} {'rule':<4} {'conv':<5} {'err mm':>6} {'pen mm':>6} {'hull mm':>7} {'FC':<5} {'margin':>7} "
          f"{'MuJoCo':<7} {'passed':<6} reason")
    for r in rows:
        mj = {True: "holds", False: "drops", None: "n/a"}[r["mujoco_passed"]]
        print(f"{r['hand']:<11} {r['rule']:<4} {str(r['converged']):<5} {r['keypoint_error_mm']:>6.1f} "
              f"{r['max_penetration_mm']:>6.1f} {r['hull_penetration_mm']:>7.1f} {str(r['force_closure']):<5} "
              f"{r['fc_margin']:>7.4f} {mj:<7} {str(r['passed']):<6} {r['reason']}")
    if pictures:
        print("pictures:\n  " + "\n  ".join(str(p) for p in pictures))
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


def _radius(grasp) -> float:
    import numpy as np

    from transfer.objects import load_object

    v = np.asarray(load_object(grasp.object_path).mesh.vertices)
    return float(np.linalg.norm(v[:, :2], axis=1).max())
