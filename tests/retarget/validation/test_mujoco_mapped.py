"""End to end on real data: the object-aware mapping's DexMV grasps (retarget.mapping, rule C, free wrist, the
bottle's convex hull) on the built-in Shadow and Schunk SVH, validated by ``validate_grasp`` with MuJoCo in the
camera frame with the data's gravity, on the built-in hand's scene and on the vendor URDF with the same q.

What the numbers say (bench/bench_mujoco_mapped.py, bench/RESULTS.md "MuJoCo checks of mapped DexMV grasps"):
no mapped frame 40-79 holds the bottle on either hand. The cause is upstream of the checks: in the capture the
thumb tip is never closer than 55 mm to the bottle in these frames (finger tips 70-120 mm in 55-79), so the
mapping, faithful to it, puts at most the palm or one finger link within 3 mm of the bottle and nothing opposes
it; closing the fingers in MuJoCo does not reach it either (tried, see the report). The "holds" assertions are
strict xfails that turn into failures when the mapping produces a closing, opposing grasp.
"""
from __future__ import annotations

import numpy as np
import pytest

from _validation_grasp_fit import dexmv_gravity_dir, dexmv_object_poses
from conftest import shared_path
from retarget.validation.hand_geometry import hand_geometry
from retarget.validation.mujoco_checks import CheckConfig
from retarget.validation.report import MujocoOptions, ValidationOptions, validate_grasp

MU = 1.0  # the MuJoCo scene's friction, also for the geometric force closure
# hand -> the frame whose mapped grasp touches the bottle most (bench_mujoco_mapped.py): palm / two SVH links
CASES = {"shadow": 50, "schunk_svh": 55}
THUMB_TIP = 4
THUMB_LINKS = {"shadow": {"thbase", "thproximal", "thhub", "thmiddle", "thdistal", "thtip"},
               "schunk_svh": {"right_hand_z", "right_hand_a", "right_hand_b", "right_hand_c", "thtip"}}


def _npz():
    return shared_path("data", "human", "dexmv_relocate_mustard.npz")


@pytest.fixture(scope="module")
def bottle():
    from transfer.objects import load_object

    return load_object(shared_path("data", "human", "dexmv_mustard_bottle_centered.obj"))


@pytest.fixture(scope="module", params=sorted(CASES))
def mapped(request, bottle):
    from hands.robot import load_hand
    from retarget.mapping import ConvexParts, Retargeter

    name, f = request.param, CASES[request.param]
    hand = load_hand(name)
    T_wo = dexmv_object_poses(_npz())
    kp = np.load(_npz())["keypoints_cam"]
    rt = Retargeter(hand, "C", wrist="free", object_parts=ConvexParts.from_meshes([bottle.mesh]))
    seq = rt.map_sequence(kp[f:f + 1], T_wo[f:f + 1])  # one frame: the compiled problem is cached on disk
    return name, hand, f, seq, kp[f], T_wo[f]


def _links_within(hand, q, T_ww, bottle, T_wo, d) -> set[str]:
    geo = hand_geometry(hand)
    pts, idx = geo.surface_points(geo.poses(q, T_ww))
    sd, _ = bottle.signed_distance_and_gradient(pts, T_wo)
    return {sh.link for sh in geo.shapes if (sd[idx == sh.index] <= d).any()}


def test_mapped_dexmv_grasp_validated_end_to_end(mapped, bottle):
    from hands.robot import load_hand

    name, hand, f, seq, kp, T_wo = mapped
    # solver test and mean error; the per-keypoint 40 mm limit is not what this end-to-end check is about
    assert bool(seq.converged_mean_only[0]), seq.frame_reasons()[0]
    q, T_ww = seq.q[0], seq.T_world_wrist[0]
    g = dexmv_gravity_dir(_npz())
    vendor = load_hand(name, model="vendor", vendor_dir=shared_path("data", "hands"))
    assert tuple(vendor.joint_names) == tuple(hand.joint_names)  # the same q drives the vendor URDF
    reps = {label: validate_grasp(h, q, T_ww, bottle, T_wo, frame=f, options=ValidationOptions(mu=MU),
                                  mujoco=MujocoOptions(config=CheckConfig()), gravity_dir=g)
            for label, h in (("built-in", hand), ("vendor", vendor))}
    for label, rep in reps.items():
        d = rep.to_dict()
        mj = rep.mujoco
        print(f"\n{name} frame {f} {label}: contacts {d['n_contacts']} fc {d['fc_margin']} pen "
              f"{d['max_penetration_mm']} mm {d['penetration_volume_cm3']} cm3 self {d['self_collision']} "
              f"dist {mj.disturbance.worst_translation_m:.3f} m {mj.disturbance.worst_rotation_deg:.0f} deg "
              f"lift {mj.lift.object_lift_m:.3f} m grav {mj.gravity.displacement_m:.3f} m")
        # what the mapping promises: on the surface, not in it, no self-collision
        assert rep.penetration.max_depth_mm < 1.0 and not rep.self_collision.in_collision
        assert rep.mujoco.stable and rep.mujoco.sim_warnings == {}
        # what it does not give yet: a grasp. One-sided contacts, no closure; the bottle falls (g·1 s ≈ 4.9 m)
        assert not rep.is_force_closure and len(rep.contacts) <= 3
        # dropped: the gravity check stops once the object is twice its limit away; the lift runs its time
        assert rep.mujoco.gravity.displacement_m > 0.04 and rep.mujoco.lift.object_lift_m < -1.0
        assert not (rep.mujoco.disturbance.passed or rep.mujoco.lift.passed or rep.passed)
    # why: the capture's thumb is far from the bottle, and the mapped thumb is too
    sd_h, _ = bottle.signed_distance_and_gradient(kp, T_wo)
    assert sd_h[THUMB_TIP] > 0.05
    near = _links_within(hand, q, T_ww, bottle, T_wo, 0.003)
    assert len(near) <= 2 and not near & THUMB_LINKS[name], near
    rep = reps["built-in"]
    if not rep.passed:
        pytest.xfail(f"the mapped {name} frame-{f} grasp does not hold: links within 3 mm {sorted(near)}, human "
                     f"thumb tip {sd_h[THUMB_TIP] * 1000:.0f} mm from the bottle (see the module doc)")


def test_opened_mapped_grasp_fails_every_check(mapped, bottle):
    name, hand, f, seq, kp, T_wo = mapped
    q_ind = np.clip(0.0, hand.lower_independent, hand.upper_independent)
    q_open = np.clip(hand.coupling.expand(q_ind), hand.lower, hand.upper)
    rep = validate_grasp(hand, q_open, seq.T_world_wrist[0], bottle, T_wo, frame=f, options=ValidationOptions(mu=MU),
                         mujoco=MujocoOptions(config=CheckConfig()), gravity_dir=dexmv_gravity_dir(_npz()))
    mj = rep.mujoco
    assert not (rep.is_force_closure or mj.disturbance.passed or mj.lift.passed or mj.gravity.passed or mj.passed
                or rep.passed)
    assert mj.gravity.displacement_m > 0.04 and mj.lift.object_lift_m < 0.0
