"""The grasp fit that stands in for the mapping on the DexMV mustard grasp (retarget.refinement.baseline and
.dexmv, through tests/_validation_grasp_fit.py): its DLS step's wrist Jacobian against finite differences of the update it makes,
the fitted fingertips on the human ones (camera frame), and the closing that brings the fingers to the bottle."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from _validation_grasp_fit import HUMAN_INDICES, config_links, fit_dexmv_grasp, fit_keypoints, kabsch
from conftest import shared_path

HANDS = {"svh": ("schunk_svh", "schunk_svh_hand_right.yml"), "shadow": ("shadow", "shadow_hand_right.yml")}
FRAME = 80


def _hand(key):
    from hands.robot import load_hand

    return load_hand(HANDS[key][0], model="vendor", vendor_dir=shared_path("data", "hands"))


def _links(key):
    return config_links(shared_path("data", "reference", "dex_retargeting_configs", "offline", HANDS[key][1]))


def test_kabsch_recovers_a_rigid_transform():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(10, 3))
    T = pin.exp6(pin.Motion(rng.normal(size=3), rng.normal(size=3))).homogeneous
    np.testing.assert_allclose(kabsch(A, A @ T[:3, :3].T + T[:3, 3]), T, atol=1e-12)


@pytest.mark.parametrize("key", sorted(HANDS))
def test_wrist_jacobian_columns_match_finite_differences_of_the_fit_update(key):
    """fit_keypoints updates T ← exp6([v; ω]) T; Hand.jacobians(..., wrist=True) must be its derivative."""
    hand, links = _hand(key), _links(key)
    rng = np.random.default_rng(0)
    q = hand.random_q(rng)
    T = pin.exp6(pin.Motion(rng.normal(size=3) * 0.3, rng.normal(size=3))).homogeneous
    J = hand.jacobians(q, links, T, independent=True, wrist=True)[:, :3, hand.n_independent:]
    eps = 1e-6
    for c in range(6):
        tw = np.zeros(6)
        tw[c] = eps
        Tp = pin.exp6(pin.Motion(tw[:3], tw[3:])).homogeneous @ T
        Tm = pin.exp6(pin.Motion(-tw[:3], -tw[3:])).homogeneous @ T
        fd = (hand.positions(q, links, Tp) - hand.positions(q, links, Tm)) / (2 * eps)
        np.testing.assert_allclose(J[:, :, c], fd, atol=1e-7)


@pytest.mark.parametrize("key", sorted(HANDS))
def test_fit_puts_fingertips_on_the_human_ones_in_the_camera_frame(key):
    hand, links = _hand(key), _links(key)
    kp = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))["keypoints_cam"][FRAME]
    targets = kp[list(HUMAN_INDICES)]
    q, _, T, rms = fit_keypoints(hand, links, targets, weights=[1.0] * 5 + [0.5] * 5)
    assert hand.within_limits(q)
    err = np.linalg.norm(hand.positions(q, links, T) - targets, axis=1)
    # Robot and human hands differ in size and joints: the fingertips land within a couple of centimetres.
    assert err[:5].mean() < 0.025, err
    assert rms == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-9)


@pytest.mark.slow
def test_closing_brings_the_svh_fingers_to_the_bottle():
    from transfer.objects import load_object

    hand = _hand("svh")
    bottle = load_object(shared_path("data", "human", "dexmv_mustard_bottle_centered.obj"))
    yml = shared_path("data", "reference", "dex_retargeting_configs", "offline", HANDS["svh"][1])
    q, T, T_wo, info = fit_dexmv_grasp(hand, yml, shared_path("data", "human", "dexmv_relocate_mustard.npz"),
                                       bottle, FRAME)
    gaps = np.array(list(info["gaps_m"].values()))
    assert hand.within_limits(q)
    assert (gaps[:4] < 0.0035).all()  # thumb, index, middle, ring within the 2 mm closing target (+ sampling)
    sd = bottle.signed_distance(hand.positions(q, info["tips"], T), T_wo)
    assert sd.min() > -0.002  # nothing inside the bottle
