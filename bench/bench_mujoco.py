"""Grasps per second per core for the full MuJoCo checks (execution + gravity + 6-direction disturbance + lift).

Cases, all on real data from ../shared except the first:
  gripper_box      test gripper (2 prismatic fingers, mimic) on a 4 cm box
  gripper_bottle   the same gripper pinching the DexMV mustard bottle (CoACD parts)
  svh_bottle       Schunk SVH URDF, DexMV frame-80 grasp fitted by bench/_grasp_fit.py, in the camera frame with
                   the data's gravity (_grasp_fit.dexmv_gravity_dir); this grasp holds
  shadow_bottle    Shadow URDF, same (this fitted grasp drops the bottle: the timing is the same work)
  shadow_mjcf_mug  Menagerie Shadow MJCF (tendons) with the YCB mug (65 V-HACD parts), hand open near it

For each case, one run compares the reference way (build the scene for every grasp) with the reused compiled
scene, on the same grasp; it prints ms per grasp, grasps/s/core, the real-time factor (simulated s / wall s)
and the ratio reference / reused. Single-threaded: MuJoCo steps on one core.

    .venv/bin/python bench/bench_mujoco.py [--repeat N] [--quick]
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")

import _grasp_fit as gf  # noqa: E402  (bench/, the script's folder)
import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from hands.robot import load_hand, load_urdf  # noqa: E402
from retarget.validation.mujoco_checks import CheckConfig, run_mujoco_checks  # noqa: E402
from retarget.validation.mujoco_scene import SceneConfig, build_scene  # noqa: E402
from transfer.parts import convex_decomposition  # noqa: E402

HERE = Path(__file__).resolve().parent
SHARED = Path(os.environ.get("RETARGET_SHARED", HERE.parents[1] / "shared"))


def cases(tmp: Path):
    from transfer.objects import load_object as load_tool

    (tmp / "g.urdf").write_text(gf.GRIPPER_URDF)
    gripper = load_urdf(tmp / "g.urdf")
    box = trimesh.creation.box(extents=[0.04] * 3)
    T_ww, T_wo = gf.gripper_poses()
    yield "gripper_box", gripper, [(box.vertices, box.faces)], SceneConfig(), np.full(2, gf.Q_CONTACT), T_ww, T_wo

    bottle = convex_decomposition(SHARED / "data/human/dexmv_mustard_bottle_centered.obj")
    T_wo = np.eye(4)
    T_wo[2, 3] = 0.2
    T_ww = np.eye(4)
    T_ww[:3, :3] = np.column_stack([(0, 0, -1), (0, 1, 0), (1, 0, 0)])
    T_ww[:3, 3] = [-0.06, 0.0, 0.2]
    cfg = SceneConfig(kp_slide=2000.0)
    sc = build_scene(gripper, bottle, cfg)
    q, T_ww, _ = gf.settle_on_object(sc, gripper, np.zeros(2), T_ww, T_wo)
    yield "gripper_bottle", gripper, bottle, cfg, q, T_ww, T_wo

    npz = SHARED / "data/human/dexmv_relocate_mustard.npz"
    tool = load_tool(SHARED / "data/human/dexmv_mustard_bottle_centered.obj")
    cam = SceneConfig(gravity_dir=tuple(gf.dexmv_gravity_dir(npz)))
    for name, yml in (("schunk_svh", "schunk_svh_hand_right.yml"), ("shadow", "shadow_hand_right.yml")):
        hand = load_hand(name, model="vendor", vendor_dir=SHARED / "data/hands")
        q, T_ww, T_wo, _ = gf.fit_dexmv_grasp(
            hand, SHARED / "data/reference/dex_retargeting_configs/offline" / yml, npz, tool, 80)
        yield f"{name.split('_')[-1]}_bottle", hand, bottle, cam, q, T_ww, T_wo

    mug = convex_decomposition(SHARED / "data/objects/ycb/025_mug/textured.obj")
    mjcf = SHARED / "data/hands_mjcf/shadow_hand/right_hand.xml"
    sc = build_scene(mjcf, mug)
    T_ww = np.eye(4)
    T_wo = np.eye(4)
    T_wo[:3, 3] = [0.0, -0.09, 0.33]  # in front of the palm
    yield "shadow_mjcf_mug", mjcf, mug, SceneConfig(), np.clip(0.0, sc.lower, sc.upper), T_ww, T_wo


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="CheckConfig.quick() (shorter simulated phases)")
    args = ap.parse_args()
    check = CheckConfig.quick() if args.quick else CheckConfig()
    import tempfile

    tmp = Path(tempfile.mkdtemp())
    print(f"check config: {'quick' if args.quick else 'default'}; repeat {args.repeat}; timestep 2 ms")
    print("| case | sim s/grasp | build+check ms (reference) | reused-scene check ms | grasps/s/core | real-time x | ratio | passed |")
    print("|---|---|---|---|---|---|---|---|")
    for name, hand, obj, cfg, q, T_ww, T_wo in cases(tmp):
        ref, reuse = [], []
        scene = build_scene(hand, obj, cfg)
        r = run_mujoco_checks(None, q, T_ww, None, T_wo, scene=scene, config=check)  # warm-up
        for _ in range(args.repeat):
            t = time.perf_counter()
            run_mujoco_checks(hand, q, T_ww, obj, T_wo, scene_config=cfg, config=check)
            ref.append(time.perf_counter() - t)
            t = time.perf_counter()
            r = run_mujoco_checks(None, q, T_ww, None, T_wo, scene=scene, config=check)
            reuse.append(time.perf_counter() - t)
        tr, tu = min(ref), min(reuse)
        print(f"| {name} | {r.sim_time_s:.2f} | {tr * 1e3:.0f} | {tu * 1e3:.0f} | {1 / tu:.2f} | "
              f"{r.sim_time_s / tu:.1f} | {tr / tu:.2f}x | {r.passed} |")


if __name__ == "__main__":
    main()
