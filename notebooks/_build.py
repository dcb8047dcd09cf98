"""Build the notebooks of this folder from the cell sources below (the .ipynb files are generated, never edited).

    .venv/bin/python notebooks/_build.py [NAME...]   # (re)write the .ipynb files, executed, with their outputs
    .venv/bin/python notebooks/_build.py --no-execute  # without outputs
    .venv/bin/python notebooks/_build.py --check       # exit 1 when a file's cells differ from what this builds

Cell ids are fixed (nbformat would draw random ones) so that rebuilding an unchanged notebook changes no cell.
The committed files carry their outputs, so a reader sees the plots without running them; tests/test_notebooks.py
checks that their cells are this script's and executes them again.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

# Shared by both notebooks: where the repository and the real data are, whichever folder Jupyter starts in.
SETUP = '''\
import os
import warnings
from pathlib import Path

# tqdm.auto wants ipywidgets for notebook bars; without them its text bars are fine
warnings.filterwarnings("ignore", message="IProgress not found")
os.environ.setdefault("MUJOCO_GL", "osmesa")  # offscreen CPU rendering; must precede the first mujoco import

ROOT = next(p for p in [Path.cwd(), *Path.cwd().parents] if (p / "pyproject.toml").exists())
SHARED = Path(os.environ.get("RETARGET_SHARED", ROOT.parent / "shared"))
if not (SHARED / "data").is_dir():
    raise FileNotFoundError(f"the real data folder {SHARED} is missing: these notebooks read ../shared beside "
                            "the checkout (or set RETARGET_SHARED to it)")
HUMAN = SHARED / "data" / "human"'''


def _cells(items) -> list:
    cells = []
    for i, (kind, text) in enumerate(items):
        cell = new_markdown_cell(text) if kind == "md" else new_code_cell(text)
        cell["id"] = f"c{i:02d}"
        cells.append(cell)
    return cells


def _notebook(items) -> nbformat.NotebookNode:
    nb = new_notebook(cells=_cells(items))
    nb.metadata = {
        "kernelspec": {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"},
        "language_info": {"name": "python"},
    }
    return nb


def keypoint_mapping() -> nbformat.NotebookNode:
    return _notebook([
        ("md", """\
# Keypoint mapping on real captures

Human hand keypoints (21 per frame, metres) in, robot joint angles out, with `retarget.mapping`:

1. the MediaPipe capture (621 frames of free motion) on the built-in Schunk SVH with the three keypoint
   rules A, B and C of the knowledge-infused grasp-synthesis paper;
2. the DexMV capture of a hand grasping the YCB mustard bottle (frames 40–79, where the hand holds it) on the
   built-in Shadow hand, with the bottle as an object the hand must stay out of.

Every frame reports whether the solver converged and why; nothing is hidden behind an average.
The first run on a new machine compiles each mapping problem once (1–2 min each; cached in
`~/.cache/retarget`)."""),
        ("code", SETUP + '''

import numpy as np
import matplotlib.pyplot as plt
from IPython.display import Markdown, display

from hands.human import load_keypoints
from hands.robot import load_hand
from retarget.mapping import ConvexParts, Retargeter'''),
        ("md", """\
## 1. MediaPipe sequence, rules A / B / C

`load_keypoints` validates the file (shape, NaN, units, handedness) and returns the positions in the
canonical MediaPipe order. A free wrist lets the solver place the robot's root as well as its joints; the
human hand is scaled to the robot's size (`scale="auto"`)."""),
        ("code", '''\
human = load_keypoints(HUMAN / "mediapipe_right_621.npz")
print(human.n_frames, "frames,", human.side, "hand, units", human.units, "- source", Path(human.source).name)

svh = load_hand("schunk_svh")
print(svh)

runs = {}
for rule in "ABC":
    rt = Retargeter(svh, rule, wrist="free")  # builds (or loads) the compiled problem once
    runs[rule] = rt.map_sequence(human.positions)
    print(f"rule {rule}: {len(rt.correspondences)} keypoint pairs:",
          ", ".join(c.keypoint for c in rt.correspondences))'''),
        ("code", '''\
rows = ["| rule | frames | converged | mean error (mm) | max error (mm) | ms / frame | failed frames |",
        "|---|---|---|---|---|---|---|"]
for rule, seq in runs.items():
    s = seq.summary()
    rows.append(f"| {rule} | {s['frames']} | {s['converged_fraction']:.3f} | {s['mean_keypoint_error_mm']:.2f} "
                f"| {s['max_keypoint_error_mm']:.1f} | {s['ms_per_frame']:.3f} | {s['failed_frames'][:10]} |")
display(Markdown("\\n".join(rows)))

# why the failed frames failed: the per-frame status is part of the result
for rule, seq in runs.items():
    bad = np.flatnonzero(~seq.converged)
    print(rule, {int(t): seq.reasons[t] for t in bad[:5]})
assert all(seq.summary()["converged_fraction"] > 0.95 for seq in runs.values())'''),
        ("code", '''\
fig, ax = plt.subplots(figsize=(9, 3))
for rule, seq in runs.items():
    ax.plot(seq.keypoint_error.mean(axis=1) * 1e3, lw=0.8, label=f"rule {rule}")
ax.axhline(20, color="k", ls=":", lw=0.8, label="error tolerance (20 mm)")
ax.set(xlabel="frame", ylabel="mean keypoint error (mm)", title="Schunk SVH, MediaPipe sequence, free wrist")
ax.legend(ncol=4)
plt.show()'''),
        ("md", """\
## 2. DexMV: grasping the mustard bottle

The DexMV keypoints and bottle poses are in the camera frame; the pose `[R | t]` is for the mesh re-centred
at its bounding-box centre (`dexmv_mustard_bottle_centered.obj`). `read_poses` turns the (T, 3, 4) poses
into `T_world_object` (T, 4, 4), projecting the slightly non-orthogonal rotations onto SO(3).

The capture puts fingers up to 30 mm *inside* the bottle (tracking error). With `object_parts` the mapping
first corrects the targets (the hand translated out, fingertip targets lifted onto the surface) and then
penalises the penetration of the robot's collision spheres. `target_shift` says how far each target moved,
`capture_error` how far the robot ends from the keypoints as captured."""),
        ("code", '''\
from transfer.objects import load_object, object_from_mesh, read_poses

frames = slice(40, 80)
dexmv = HUMAN / "dexmv_relocate_mustard.npz"
k_cam = np.load(dexmv)["keypoints_cam"][frames]
T_world_object = read_poses(dexmv, "mustard_pose_cam")[frames]
bottle = load_object(HUMAN / "dexmv_mustard_bottle_centered.obj")
print(k_cam.shape, T_world_object.shape, bottle)

shadow = load_hand("shadow")
rt = Retargeter(shadow, "C", wrist="free", object_parts=ConvexParts.from_meshes([bottle.mesh]))
seq = rt.map_sequence(k_cam, T_world_object)
seq.summary()'''),
        ("md", """\
The mapping's `max_penetration` (m, 0 when outside) comes from its own sphere model of the hand. The exact check,
`retarget.validation.penetration.penetration`, measures the depth of the robot's real collision geometry
into the bottle; here into the bottle's convex hull, which is what the mapping was asked to avoid
(`ConvexParts.from_meshes` of one mesh is its hull)."""),
        ("code", '''\
from tqdm import tqdm

from retarget.validation.penetration import penetration

hull = object_from_mesh(bottle.mesh.convex_hull, name="mustard_hull")
exact = np.array([
    penetration(shadow, seq.q[t], seq.T_world_wrist[t], hull, T_world_object[t], voxel=0.004).max_depth_m
    for t in tqdm(range(len(seq)), desc="exact penetration", mininterval=5)
])
# how deep the keypoints as captured are inside the same hull: what the target correction had to undo
captured_depth = np.array([-hull.signed_distance(k_cam[t], T_world_object[t]).min() for t in range(len(seq))])
print(f"captured keypoints: up to {captured_depth.max() * 1e3:.1f} mm inside the hull; mapped hand: exact "
      f"penetration max {exact.max() * 1e3:.2f} mm, frames deeper than 1 mm: {(exact > 1e-3).sum()}")

t_axis = np.arange(frames.start, frames.stop)
fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
axes[0].plot(t_axis, seq.target_shift.mean(1) * 1e3, label="mean over keypoints")
axes[0].plot(t_axis, seq.target_shift.max(1) * 1e3, label="max over keypoints")
axes[0].set_ylabel("target_shift (mm)")
axes[1].plot(t_axis, seq.capture_error.mean(1) * 1e3, label="capture_error (vs. captured keypoints)")
axes[1].plot(t_axis, seq.keypoint_error.mean(1) * 1e3, label="keypoint_error (vs. corrected targets)")
axes[1].set_ylabel("mean error (mm)")
axes[2].plot(t_axis, np.maximum(captured_depth, 0) * 1e3, "k--", lw=0.8, label="captured keypoints (deepest)")
axes[2].plot(t_axis, seq.max_penetration * 1e3, label="mapped hand, the mapping's spheres")
axes[2].plot(t_axis, exact * 1e3, "o", ms=3, label="mapped hand, exact (collision geometry)")
axes[2].axhline(0, color="k", lw=0.6)
axes[2].set(ylabel="depth inside the hull (mm)", xlabel="DexMV frame")
for ax in axes:
    ax.legend(fontsize=8)
axes[0].set_title("Shadow hand, rule C, free wrist, mustard bottle as object")
plt.tight_layout()
plt.show()

print(f"converged: {seq.converged.mean():.0%} (solver test, mean <= 20 mm, every keypoint <= 40 mm); "
      f"mean-only: {seq.converged_mean_only.mean():.0%}")
for t, r in zip(t_axis, seq.frame_reasons()):
    if not r.startswith("converged"):
        print(f"  frame {t}: {r}")
assert seq.converged_mean_only.all(), seq.frame_reasons()
assert exact.max() < 1e-3  # every link of the mapped hand stays out of the bottle'''),
    ])


def grasp_validation() -> nbformat.NotebookNode:
    return _notebook([
        ("md", """\
# Grasp validation: force closure and MuJoCo

1. `retarget.force_closure` on contacts whose answer is known by hand;
2. a Schunk SVH grasp (vendor URDF) of the DexMV mustard bottle at frame 80, checked by `validate_grasp`:
   contacts, force-closure margin, penetration, self-collision and the MuJoCo checks (disturbance, lift,
   gravity), with renders before and after;
3. the same wrist pose with the fingers opened, which must fail;
4. refinement: Shadow's mapped DexMV frame 42 drops the bottle; `retarget.refine` makes it hold."""),
        ("code", SETUP + '''

import json
import sys

import numpy as np
import matplotlib.pyplot as plt
from PIL import Image

from retarget import force_closure'''),
        ("md", """\
## 1. Force closure on analytic contacts

Contacts are points on the object with unit normals pointing *into* it, and a Coulomb friction coefficient
μ. Each friction cone is approximated by k edges; the grasp is force closure when the origin lies strictly
inside the convex hull of the contact wrenches. The margin is then the radius of the largest ball about the
origin inside that hull (a Ferrari–Canny-style quality, unit forces; torques scaled by the contacts'
radius); when the origin is outside, the margin is minus its distance to the hull.

On a sphere of radius 3 cm:
- four contacts at the vertices of a regular tetrahedron with friction: closure;
- the same four contacts without friction: the normals all pass through the centre, so no contact force
  makes a torque: the wrenches span 3 of 6 dimensions;
- an antipodal pinch (two contacts): nothing resists a rotation about the line through them;
- three contacts 120° apart on the equator, with friction: closure."""),
        ("code", '''\
R = 0.03
tetra = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)
pinch = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
a = np.radians([0, 120, 240])
ring = np.column_stack([np.cos(a), np.sin(a), np.zeros(3)])
cases = {  # name: (outward unit directions of the contact points, mu)
    "tetrahedron, mu 0.5": (tetra, 0.5),
    "tetrahedron, mu 0": (tetra, 0.0),
    "antipodal pinch, mu 0.5": (pinch, 0.5),
    "three on the equator, mu 0.5": (ring, 0.5),
}
results = {}
for name, (u, mu) in cases.items():
    r = force_closure(R * u, -u, mu)  # points on the sphere, normals pointing into it
    results[name] = r
    print(f"{name:30s} closure={r.is_force_closure!s:5s} verdict={r.verdict:15s} margin={r.margin:+.4f} "
          f"rank={r.rank}")
assert [r.is_force_closure for r in results.values()] == [True, False, False, True]'''),
        ("code", '''\
mus = np.linspace(0.05, 1.0, 20)
margins = [force_closure(R * tetra, -tetra, m).margin for m in mus]
fig, ax = plt.subplots(figsize=(6, 3))
ax.plot(mus, margins, "o-", ms=3)
ax.set(xlabel="friction coefficient mu", ylabel="force-closure margin", title="tetrahedral grasp of a sphere")
plt.show()
assert np.all(np.diff(margins) > -1e-9)  # more friction never makes the grasp worse'''),
        ("md", """\
## 2. A Schunk SVH grasp of the DexMV bottle, frame 80

The grasp is fitted to the captured keypoints by `bench/_grasp_fit.py` (the helper the tests and the
benchmarks share): keypoints matched with damped least squares to the link list of dex-retargeting's SVH
configuration, fingers opened, the wrist backed out of the bottle, each finger closed until it is 2 mm
from the surface.

Everything happens in the DexMV camera frame. Gravity there is not −z: `dexmv_gravity_dir` takes it from the
data, as minus the mean axis of the standing bottle over frames 0–39. Friction μ = 1 is the MuJoCo scene's,
used for the geometric force closure as well."""),
        ("code", '''\
sys.path.insert(0, str(ROOT / "bench"))  # bench/ is a folder of scripts, not a package
import _grasp_fit

from hands.robot import load_hand
from retarget.validation import MujocoOptions, ValidationOptions, validate_grasp
from retarget.validation.mujoco_checks import CheckConfig
from transfer.objects import load_object

FRAME, MU = 80, 1.0
dexmv = HUMAN / "dexmv_relocate_mustard.npz"
bottle = load_object(HUMAN / "dexmv_mustard_bottle_centered.obj")
svh = load_hand("schunk_svh", model="vendor", vendor_dir=SHARED / "data" / "hands")
config = SHARED / "data" / "reference" / "dex_retargeting_configs" / "offline" / "schunk_svh_hand_right.yml"
q, T_world_wrist, T_world_object, info = _grasp_fit.fit_dexmv_grasp(svh, config, dexmv, bottle, FRAME)
gravity_dir = _grasp_fit.dexmv_gravity_dir(dexmv)
print(f"keypoint fit rms {info['fit_rms_m'] * 1e3:.1f} mm; finger gaps after closing (mm):",
      {tip: round(g * 1e3, 2) for tip, g in info["gaps_m"].items()})
print("gravity in the camera frame:", np.round(gravity_dir, 3))'''),
        ("code", '''\
import tempfile

render_dir = Path(tempfile.mkdtemp(prefix="retarget_nb_"))
report = validate_grasp(svh, q, T_world_wrist, bottle, T_world_object, frame=FRAME,
                        options=ValidationOptions(mu=MU), gravity_dir=gravity_dir,
                        mujoco=MujocoOptions(config=CheckConfig(), render_dir=render_dir, render_prefix="held"))
print(json.dumps(report.to_dict(), indent=1))'''),
        ("code", '''\
def show_renders(paths, title):
    fig, axes = plt.subplots(1, len(paths), figsize=(4 * len(paths), 3.2))
    for ax, p in zip(axes, paths):
        ax.imshow(Image.open(p))
        ax.set_title(Path(p).stem.split("_", 1)[1])
        ax.axis("off")
    fig.suptitle(title)
    plt.tight_layout()
    plt.show()


show_renders(report.mujoco.renders, "SVH, DexMV frame 80: before the grasp, grasped, after the 10 cm lift")
mj = report.mujoco
print(f"passed {report.passed}: force closure {report.is_force_closure} (margin {report.fc_margin:.3f}), "
      f"max penetration {report.penetration.max_depth_mm:.2f} mm, MuJoCo {mj.passed} (lift "
      f"{mj.lift.object_lift_m * 100:.1f} cm, worst disturbance {mj.disturbance.worst_translation_m * 1e3:.1f} mm, "
      f"gravity {mj.gravity.displacement_m * 1e3:.1f} mm)")
assert report.passed and mj.passed'''),
        ("md", """\
## 3. The same wrist with the fingers opened

Every independent joint at 0 (clipped into its limits), the coupled joints following: the hand no longer
wraps the bottle, and the checks must say so."""),
        ("code", '''\
q_open = np.clip(svh.coupling.expand(np.clip(0.0, svh.lower_independent, svh.upper_independent)),
                 svh.lower, svh.upper)
opened = validate_grasp(svh, q_open, T_world_wrist, bottle, T_world_object, frame=FRAME,
                        options=ValidationOptions(mu=MU), gravity_dir=gravity_dir,
                        mujoco=MujocoOptions(config=CheckConfig(), render_dir=render_dir, render_prefix="opened"))
d = opened.to_dict()
print(json.dumps({k: d[k] for k in ("passed", "force_closure", "fc_margin", "fc_verdict", "n_contacts")}
                 | {f"mujoco_{k}": d["mujoco"][k] for k in ("passed", "disturbance_passed", "lift_passed",
                                                          "gravity_displacement_m")}
                 | {"lift_object_m": d["mujoco"]["details"]["lift_object_m"]}, indent=1))
show_renders(opened.mujoco.renders, "fingers opened: the bottle is not held")
mo = opened.mujoco
assert not (opened.passed or mo.passed or mo.lift.passed or mo.disturbance.passed or mo.gravity.passed)'''),
        ("md", """\
## 4. Refinement: a mapped grasp that drops the bottle, made to hold

Shadow mapped onto DexMV frame 42 with the object-aware mapping (`retarget.map_keypoints`): faithful to the
capture, but the captured hand is beside the bottle (thumb 55 mm off), so the pose does not hold.
`retarget.refine` (contact intent from the capture → contact optimisation → closed-loop MuJoCo execution, then
re-seating the palm on the bottle when the refined pose drops it) returns a grasp with its status, the strategy
that held, every attempt and why it failed, and the settled configuration (the annotation). Renders: the
mapped pose, and the settled grasp after release and hold."""),
        ("code", '''\
import retarget
from retarget.refinement.dexmv import dexmv_object_poses
from retarget.validation.mujoco_scene import SceneConfig, build_scene
from retarget.validation.render import render_image

shadow = retarget.load_hand("shadow")
kp_all = retarget.load_keypoints(dexmv, key="keypoints_cam").positions
T_bottle = dexmv_object_poses(dexmv)
F2 = 42
mapped = retarget.map_keypoints(shadow, kp_all[F2], bottle, T_bottle[F2])
refined = retarget.refine(shadow, mapped, bottle, T_bottle[F2], keypoints=kp_all[F2], gravity_dir=gravity_dir)
g = refined.grasps[0]
print(f"mapping converged {bool(mapped.converged[0])}; refinement: {g.status} by {g.strategy!r} after "
      f"{g.attempts} attempts ({g.seconds:.1f} s)")
for strategy, status, why in g.attempt_log:
    print(f"  {strategy:40s} {status:9s} {why[:90]}")
print(f"settled grasp: force-closure margin {g.settled_fc_margin:.3f}, refined-q penetration "
      f"{g.max_penetration_m * 1e3:.2f} mm, fingertips moved {g.tip_displacement_m * 1e3:.0f} mm, wrist turned "
      f"{g.wrist_turn_deg:.0f} deg")

scene = build_scene(shadow, [(np.asarray(bottle.vertices), np.asarray(bottle.faces))],
                    SceneConfig(gravity_dir=tuple(gravity_dir)))
views = []
scene.reset(np.asarray(mapped.q[0]), np.asarray(mapped.T_world_wrist[0]), T_bottle[F2])
views.append(("mapped (does not hold)", render_image(scene, width=360, height=300)))
scene.reset(np.asarray(g.settled_q), np.asarray(g.T_world_wrist_settled), np.asarray(g.T_world_object_settled))
views.append((f"refined: {g.strategy} ({g.status})", render_image(scene, width=360, height=300)))
fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
for ax, (title, image) in zip(axes, views):
    ax.imshow(image)
    ax.set_title(title, fontsize=9)
    ax.axis("off")
plt.tight_layout()
plt.show()
assert g.held and g.attempts >= 2'''),
    ])


def transfer_demo() -> nbformat.NotebookNode:
    return _notebook([
        ("md", """\
# Intra-class grasp transfer: cup 065-a to cup 065-d

1. a human power grasp synthesised on the small cup (`transfer.synthesize_grasp`);
2. the cup aligned to the larger cup and the sequence of interpolated shapes between them;
3. the grasp carried along the sequence and refined at each step (`transfer.transport.transfer_grasp`), against
   the plain copy after alignment;
4. the transferred keypoints mapped to the Schunk SVH (rule C, free wrist; without the object here, whose mapping
   problem compiles for minutes per object: `retarget transfer --hand` maps with it)."""),
        ("code", SETUP + '''

import numpy as np
import matplotlib.pyplot as plt

from hands.human.model import BONES
from transfer import align, load_object, synthesize_grasp
from transfer.interpolation import shape_sequence
from transfer.transport import BaseHand, TransferOptions, transfer_grasp

YCB = SHARED / "data" / "objects" / "ycb"
base = load_object(YCB / "065-a_cups" / "textured.obj")
target = load_object(YCB / "065-d_cups" / "textured.obj")


def draw(ax, vertices, keypoints=None, title="", color="tab:gray", hand="tab:red"):
    v = vertices[:: max(1, len(vertices) // 1500)]
    ax.scatter(*v.T, s=1, c=color, alpha=0.4)
    if keypoints is not None:
        for _, i, j in BONES:
            ax.plot(*np.stack([keypoints[i], keypoints[j]]).T, c=hand, lw=2)
    ax.set_title(title)
    ax.set_box_aspect((1, 1, 1))
    ax.set_axis_off()'''),
        ("md", "## 1. The base grasp"),
        ("code", '''\
grasp = synthesize_grasp(base, "power", intent="use", seed=0)
print(grasp.summary())
assert grasp.success and grasp.max_penetration < 0.002
fig = plt.figure(figsize=(5, 5))
draw(fig.add_subplot(projection="3d"), base.vertices, grasp.keypoints, "base grasp on 065-a_cups")
plt.show()'''),
        ("md", "## 2. Alignment and the shape sequence"),
        ("code", '''\
al = align(base, target)
print(f"alignment residual {al.residual_mm:.2f} mm, symmetric axes {al.symmetric_axes}, plausible {al.plausible}")
seq = shape_sequence(base, target, al, steps=4)
fig = plt.figure(figsize=(15, 3.5))
for k in range(len(seq)):
    V, F = seq.surface(k)
    draw(fig.add_subplot(1, len(seq), k + 1, projection="3d"), V, title=f"alpha = {seq.alphas[k]:.2f}")
plt.show()'''),
        ("md", "## 3. Copy after alignment versus transfer"),
        ("code", '''\
bh = BaseHand.from_grasp(grasp)
copy = transfer_grasp(base, target, bh, TransferOptions(variant="copy"), alignment=al, sequence=seq)
full = transfer_grasp(base, target, bh, alignment=al, sequence=seq)
for r in (copy, full):
    print(r.variant, {k: round(v, 4) if isinstance(v, float) else v for k, v in r.summary_dict().items()})
assert full.penetration_volume < copy.penetration_volume and full.max_penetration < 0.002
fig = plt.figure(figsize=(10, 5))
draw(fig.add_subplot(1, 2, 1, projection="3d"), target.vertices, copy.keypoints, "copy (inside the cup)")
draw(fig.add_subplot(1, 2, 2, projection="3d"), target.vertices, full.keypoints, "transferred")
plt.show()'''),
        ("md", "## 4. The robot grasp (Schunk SVH)"),
        ("code", '''\
from hands.robot import load_hand
from retarget.mapping import Retargeter

hand = load_hand("schunk_svh")
rt = Retargeter(hand, "C", wrist="free")
res = rt.map(np.asarray(full.keypoints))
T = np.asarray(res.T_world_wrist)
robot_points = hand.keypoints(res.q) @ T[:3, :3].T + T[:3, 3]
print(f"mapping converged: {res.converged} ({res.reason}), mean keypoint error "
      f"{1e3 * np.mean(res.keypoint_error):.1f} mm")
fig = plt.figure(figsize=(5, 5))
ax = fig.add_subplot(projection="3d")
draw(ax, target.vertices, full.keypoints, "human (red) and SVH keypoints (blue)")
ax.scatter(*robot_points.T, c="tab:blue", s=30)
plt.show()'''),
    ])


def rule_study() -> nbformat.NotebookNode:
    return _notebook([
        ("md", """\
# The mapping-rule study on your hands and grasps

`retarget.study.run_study` runs hands × rules × grasps through the per-grasp pipeline (map → validate) and tabulates
the paper's metrics — the **average maximum penetration** (mm) of the mapped robot hand into the tool's collision
hull and the **convergence rate** — with keypoint error and force closure. Here: the DexMV bottle grasp (contact
frames 42–44) on the Schunk SVH and the Shadow hand, rules A, B and C, mapped on the keypoints alone as the paper
does (`object_term=False`), MuJoCo skipped to keep the notebook short (`retarget study` runs it by default). The
paper's reference (a drill, its own hand): rule A 29.2 mm / 0 %, B 4.2 mm / 100 %, C 3.1 mm / 100 %."""),
        ("code", SETUP + '''

from retarget.study import PipelineOptions, run_study
from retarget.study.grasps import expand_group

grasps = expand_group({
    "name": "dexmv", "keypoints": str(HUMAN / "dexmv_relocate_mustard.npz"), "key": "keypoints_cam",
    "frames": "42:45", "object": str(HUMAN / "dexmv_mustard_bottle_centered.obj"),
    "T_world_object": f"{HUMAN / 'dexmv_relocate_mustard.npz'}:mustard_pose_cam", "gravity_dir": "-object_z",
    "category": "bottle", "intent": "hold"}, HUMAN, "notebook")
res = run_study(["schunk_svh", "shadow"], ["A", "B", "C"], grasps,
                PipelineOptions(object_term=False, mujoco=False), progress=False)
print(res.markdown())'''),
        ("md", "The same table as plots (the dotted lines are the paper's numbers for each rule):"),
        ("code", '''\
from IPython.display import Image, display

paths = res.write(Path("out") / "rule_study")
display(Image(filename=str(paths["plot"])))
for r in res.table:
    assert 0.0 <= r["convergence_rate"] <= 1.0 and r["avg_max_hull_penetration_mm"] >= 0.0'''),
        ("md", """\
Per grasp, the rows behind the table (every check's numbers, the status and the reason of a failure) are in
`grasps.csv`; the spread of the per-grasp hull penetration behind each average:"""),
        ("code", '''\
import matplotlib.pyplot as plt

fig, ax = plt.subplots(figsize=(7, 3))
labels = [f"{r['hand']} {r['rule']}" for r in res.table]
data = [[x["hull_penetration_mm"] for x in res.rows if (x["hand"], x["rule"]) == (r["hand"], r["rule"])]
        for r in res.table]
ax.boxplot(data)
ax.set_xticks(range(1, len(labels) + 1), labels, rotation=20)
ax.set_ylabel("max hull penetration per grasp (mm)")
plt.tight_layout()
plt.show()'''),
    ])


def dataset_exploration() -> nbformat.NotebookNode:
    return _notebook([
        ("md", """\
# An annotation dataset: build, read, explore

`retarget dataset build` turns human grasps (a manifest of keypoint files, objects, poses, categories, intents)
into validated annotations for several hands, as Parquet shards (schema: `retarget.dataset.schema`), split by
object 8.5 : 1.5. Here a small one that needs no files: the human hand model's power grasps on handles fitted to
it (`retarget.study.handle`), three handles × two frames, on the Inspire and Allegro hands, rule C, mapped on the
keypoints alone and checked without MuJoCo (seconds instead of minutes)."""),
        ("code", SETUP + '''

import tempfile

import numpy as np

from retarget.study.handle import closed_hand, handle_grasp

work = Path(tempfile.mkdtemp(prefix="dataset_nb_"))
CLOSURES = [0.5, 0.58, 0.66]
lines = []
for i, c in enumerate(CLOSURES):
    g = handle_grasp(work / f"h{i}", closure=c, name=f"handle{i}")
    np.save(work / f"h{i}" / "kp.npy", np.stack([closed_hand(c + 0.02 * j) for j in range(2)]))
    np.save(work / f"h{i}" / "pose.npy", g.T_world_object)
    lines += ["[[grasp]]", f'name = "handle{i}"', f'keypoints = "h{i}/kp.npy"', f'object = "h{i}/handle{i}.obj"',
              f'T_world_object = "h{i}/pose.npy"', f'category = "{["hammer", "knife", "drill"][i]}"',
              'intent = "use"', ""]
(work / "grasps.toml").write_text("\\n".join(lines))
print((work / "grasps.toml").read_text()[:330])'''),
        ("code", '''\
from retarget.dataset import build_dataset, info, read_annotations
from retarget.study import PipelineOptions

rep = build_dataset(work / "grasps.toml", ["inspire", "allegro"], work / "ds", rules=["C"], workers=2,
                    options=PipelineOptions(object_term=False, mujoco=False), shard_size=4, progress=False)
print(rep)
d = info(work / "ds")
print({k: d[k] for k in ("annotations", "passed", "by_hand", "by_split", "by_status")})
assert rep.complete and d["annotations"] == 12'''),
        ("md", "Every row holds the hand pose (R as wxyz, T), the joint angles, the actuator commands and every check:"),
        ("code", '''\
t = read_annotations(work / "ds")
r = t.slice(0, 1).to_pylist()[0]
for k in ("annotation_id", "split", "status", "wrist_quat_wxyz", "wrist_pos", "actuators", "converged",
          "keypoint_error_mm", "hull_penetration_mm", "force_closure", "fc_margin", "max_penetration_mm"):
    print(f"{k:>20}: {r[k]}")'''),
        ("code", '''\
import matplotlib.pyplot as plt

rows = t.to_pylist()
fig, axes = plt.subplots(1, 2, figsize=(9, 3))
for hand in ("inspire", "allegro"):
    hr = [x for x in rows if x["hand"] == hand]
    axes[0].hist([x["hull_penetration_mm"] for x in hr], bins=8, alpha=0.6, label=hand)
    axes[1].scatter([x["keypoint_error_mm"] for x in hr], [x["fc_margin"] for x in hr], label=hand, s=15)
axes[0].set_xlabel("max penetration into the handle's hull (mm)")
axes[0].legend()
axes[1].set_xlabel("keypoint error (mm)")
axes[1].set_ylabel("force-closure margin")
plt.tight_layout()
plt.show()'''),
        ("md", "One annotation in the 3-D viewer (self-contained HTML; drag to rotate, wheel to zoom):"),
        ("code", '''\
import html

from IPython.display import HTML, display

from hands.robot import load_hand
from retarget.study.pipeline import pose_from_row
from retarget.viewer import grasp_scene, scene_html
from transfer.objects import load_object

ok = [x for x in rows if x["status"] == "ok" and x["hand"] == "inspire"][0]
i = int(ok["object"][-1])
g = handle_grasp(work / f"h{i}", closure=CLOSURES[i], name=f"handle{i}")
scene = grasp_scene(load_hand("inspire"), ok["q"], pose_from_row(ok), load_object(g.object_path),
                    g.T_world_object, g.keypoints, title=ok["annotation_id"])
display(HTML(f'<iframe srcdoc="{html.escape(scene_html(scene))}" width="640" height="420" '
             'style="border:0"></iframe>'))'''),
    ])


NOTEBOOKS = {
    "01_keypoint_mapping.ipynb": keypoint_mapping,
    "02_grasp_validation.ipynb": grasp_validation,
    "03_transfer.ipynb": transfer_demo,
    "04_rule_study.ipynb": rule_study,
    "05_dataset_exploration.ipynb": dataset_exploration,
}


def build() -> dict[str, str]:
    """File name -> the notebook's JSON text as this script writes it."""
    out = {}
    for name, make in NOTEBOOKS.items():
        nb = make()
        nbformat.validate(nb)
        out[name] = nbformat.writes(nb) + "\n"
    return out


def sources(nb) -> list[tuple[str, str, str]]:
    """(id, type, source) of every cell: what this script decides (outputs come from running it)."""
    return [(c.get("id", ""), c.cell_type, c.source) for c in nb.cells]


def execute(text: str, timeout: int = 1200) -> str:
    """The notebook run top to bottom in this folder (python3 kernel, MUJOCO_GL=osmesa), with its outputs."""
    import os

    import nbclient

    os.environ.setdefault("MUJOCO_GL", "osmesa")
    nb = nbformat.reads(text, as_version=4)
    nbclient.NotebookClient(nb, kernel_name="python3", timeout=timeout,
                            resources={"metadata": {"path": str(HERE)}}).execute()
    return nbformat.writes(nb) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="only compare the cells' sources, write nothing")
    ap.add_argument("--no-execute", action="store_true", help="write the notebooks without running them")
    ap.add_argument("names", nargs="*", help="only these notebooks (default all)")
    args = ap.parse_args(argv)
    stale = []
    for name, text in build().items():
        if args.names and name not in args.names:
            continue
        path = HERE / name
        if args.check:
            if not path.exists() or sources(nbformat.read(path, as_version=4)) != sources(
                    nbformat.reads(text, as_version=4)):
                stale.append(name)
        else:
            path.write_text(text if args.no_execute else execute(text))
            print("wrote", path)
    if stale:
        print("out of date (run notebooks/_build.py):", ", ".join(stale), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
