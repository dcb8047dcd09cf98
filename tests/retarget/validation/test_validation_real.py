"""Real data end to end: DexMV mustard-bottle grasps fitted onto the vendor SVH and Shadow hands, validated.

The grasp of one frame is fitted by tests/_validation_grasp_fit.py (the mapping issue is not built yet): DLS of
the dex-retargeting keypoint links onto the human keypoints, fingers opened, wrist backed out of the bottle (the
capture has fingers inside it), fingers closed until contact. μ = 1.0, the friction of the MuJoCo scene. The
frames are the ones where the fitted hand wraps the bottle (the captured thumb stays 4-10 cm from the bottle in
every frame; the robot thumb reaches it in these). Numbers are printed (pytest -s) for the report.
"""
from __future__ import annotations

import numpy as np
import pytest

from _validation_grasp_fit import finger_joints, fit_dexmv_grasp, open_fingers
from conftest import shared_path
from hands.robot import load_urdf
from retarget.validation.penetration import penetration
from retarget.validation.report import ValidationOptions, validate_grasp
from transfer.objects import load_object

# hand -> (folder, URDF, dex-retargeting config, frame, force closure expected)
CASES = {
    "shadow": ("shadow", "shadow_hand_right.urdf", "shadow_hand_right.yml", 81, False),
    "svh": ("schunk_svh", "schunk_svh_hand_right.urdf", "schunk_svh_hand_right.yml", 80, True),
}
MU = 1.0


@pytest.fixture(scope="module")
def bottle():
    return load_object(shared_path("data", "human", "dexmv_mustard_bottle_centered.obj"))


@pytest.fixture(scope="module", params=sorted(CASES))
def fitted(request, bottle):
    folder, urdf, yml, frame, _ = CASES[request.param]
    hand = load_urdf(shared_path("data", "hands", folder, urdf))
    yml = shared_path("data", "reference", "dex_retargeting_configs", "offline", yml)
    npz = shared_path("data", "human", "dexmv_relocate_mustard.npz")
    q, T, T_obj, info = fit_dexmv_grasp(hand, yml, npz, bottle, frame)
    return request.param, hand, q, T, T_obj, info, frame, yml


@pytest.mark.slow
def test_fitted_grasp_validated_end_to_end(fitted, bottle):
    name, hand, q, T, T_obj, info, frame, _ = fitted
    rep = validate_grasp(hand, q, T, bottle, T_obj, frame=frame, options=ValidationOptions(mu=MU))
    d = rep.to_dict()
    print(f"\n{name} frame {frame}: fit rms {info['fit_rms_m'] * 1000:.1f} mm, gaps (mm) "
          f"{ {k: round(v * 1000, 1) for k, v in info['gaps_m'].items()} }\n  " +
          ", ".join(f"{k}={d[k]}" for k in ("force_closure", "fc_margin", "fc_verdict", "max_penetration_mm",
                                            "penetration_volume_cm3", "self_collision", "n_contacts"))
          + f"\n  contacts {d['contact_links']}\n  self-collision pairs {d['self_collision_pairs']}"
          + f"\n  seconds {d['seconds']}")
    closure_expected = CASES[name][4]
    assert rep.is_force_closure == closure_expected
    if closure_expected:  # SVH, frame 80: thumb against four fingers, no penetration, no self-collision
        assert rep.fc_margin > 0.05 and rep.passed
    else:  # Shadow, frame 81: the thumb stops ~4 mm short of the bottle, the hull misses the origin narrowly
        assert -0.2 < rep.fc_margin < 0
    assert len(rep.contacts) >= 5
    assert rep.penetration.max_depth_mm < 1.0 and rep.penetration.volume_cm3 < 0.01
    assert info["gaps_m"][info["tips"][0]] < 0.005  # the thumb reaches the bottle (within the contact threshold)
    # the margin is the same in the batched kernel
    from retarget.validation.force_closure import force_closure_batch

    com = T_obj[:3, :3] @ bottle.center_of_mass + T_obj[:3, 3]
    b = force_closure_batch([rep.contacts.points], [rep.contacts.normals], MU, centers=com[None])
    assert b.margin[0] == pytest.approx(rep.fc_margin, abs=1e-10)


def test_opened_fingers_fail_the_contact_and_closure_checks(fitted, bottle):
    name, hand, q, T, T_obj, info, frame, _ = fitted
    good = validate_grasp(hand, q, T, bottle, T_obj, frame=frame, options=ValidationOptions(mu=MU))
    q_ind = hand.coupling.reduce(q)[0]
    own = finger_joints(hand, q, info["tips"])
    # every finger's own joints back to rest (the open hand), the wrist where it was
    q_open = np.clip(hand.coupling.expand(open_fingers(hand, q_ind, own)), hand.lower, hand.upper)
    bad = validate_grasp(hand, q_open, T, bottle, T_obj, frame=frame, options=ValidationOptions(mu=MU))
    print(f"\n{name} opened: force_closure={bad.is_force_closure} fc_margin={bad.fc_margin} "
          f"contacts={list(bad.contacts.links)} passed={bad.passed}")
    assert not bad.is_force_closure and not bad.passed
    assert len(bad.contacts) < len(good.contacts)
    assert np.isnan(bad.fc_margin) or bad.fc_margin <= 0


@pytest.mark.slow
def test_penetration_volume_sensitivity_to_the_voxel_size(fitted, bottle):
    name, hand, q, T, T_obj, info, frame, _ = fitted
    # push the grasp 4 mm into the bottle along its contacts' mean inward normal: a measurable overlap
    c = validate_grasp(hand, q, T, bottle, T_obj, frame=frame, options=ValidationOptions(mu=MU)).contacts
    d = c.normals.mean(axis=0)
    T_in = T.copy()
    T_in[:3, 3] += 0.004 * d / np.linalg.norm(d)
    vols = {h: penetration(hand, q, T_in, bottle, T_obj, voxel=h).volume_cm3 for h in (0.002, 0.001, 0.0005)}
    print(f"\n{name} pushed 4 mm: volume cm3 by voxel {vols}")
    assert vols[0.0005] > 0.01
    assert abs(vols[0.001] - vols[0.0005]) / vols[0.0005] < 0.15
