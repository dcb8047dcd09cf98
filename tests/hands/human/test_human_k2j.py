"""K2J (theta_H from keypoints), the palm frame and the canonical wrist frame."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import shared_path
from hands.errors import InputError, UnknownNameError
from hands.human.angles import ANGLE_INDEX, K2J_ANGLE_NAMES
from hands.human.frames import palm_frame_np, to_wrist_frame, wrist_frame
from hands.human.k2j import k2j
from hands.human.model import N_BONES, HandParams, HumanHandModel

MODEL = HumanHandModel()


def _rigid(rng, n):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return T


def test_names_are_stable_and_documented():
    assert len(K2J_ANGLE_NAMES) == 21 and len(set(K2J_ANGLE_NAMES)) == 21
    for name in ("index_mcp_abduction", "index_mcp_flexion", "index_pip_flexion", "index_dip_flexion",
                 "thumb_cmc_abduction", "thumb_cmc_flexion", "thumb_mcp_flexion", "thumb_ip_flexion",
                 "pinky_dip_flexion", "thumb_mcp_abduction"):
        assert name in K2J_ANGLE_NAMES
    import hands.human.angles as angles_doc
    for name in K2J_ANGLE_NAMES:  # each angle (the four fingers as f_...) has its paragraph
        generic = "f_" + name.split("_", 1)[1] if name.split("_")[0] in ("index", "middle", "ring", "pinky") else name
        assert f"``{generic}``" in angles_doc.__doc__, name


def test_k2j_recovers_the_model_angles_in_any_frame():
    rng = np.random.default_rng(0)
    n = 400
    A = MODEL.random_angles(rng, n)
    p = HandParams(A, _rigid(rng, n), global_scale=1.1, bone_scale=rng.uniform(0.85, 1.15, N_BONES),
                   palm_angles=MODEL.template_palm_angles + rng.normal(size=7) * 0.05)
    J = k2j(MODEL.keypoints(p))
    assert J.angles.shape == (n, 21) and J.names == K2J_ANGLE_NAMES
    np.testing.assert_allclose(J.angles, A, atol=1e-9)
    np.testing.assert_allclose(J.planarity_residual, 0.0, atol=1e-12)


def test_k2j_past_ninety_degrees_of_mcp_flexion_keeps_abduction_small():
    a = np.zeros(21)
    a[ANGLE_INDEX["ring_mcp_flexion"]] = np.deg2rad(98.0)
    a[ANGLE_INDEX["ring_mcp_abduction"]] = np.deg2rad(7.0)
    J = k2j(MODEL.keypoints(MODEL.params(a)))
    assert J["ring_mcp_flexion"] == pytest.approx(np.deg2rad(98.0), abs=1e-9)
    assert J["ring_mcp_abduction"] == pytest.approx(np.deg2rad(7.0), abs=1e-9)


def test_k2j_signs_on_hand_built_keypoints():
    """A hand built by hand in the palm frame: each angle's sign and zero as documented."""
    kp = np.array(MODEL.keypoints(MODEL.params()))
    _, nu, l, d = palm_frame_np(kp)
    # Index: proximal phalanx 30 deg towards the palm and 10 deg towards the thumb; middle bent 45 deg
    # further (PIP), distal straight back by -10 deg (DIP hyperextension).
    e1 = np.deg2rad(30)
    h = np.cos(np.deg2rad(10)) * d + np.sin(np.deg2rad(10)) * l
    u1 = np.cos(e1) * h + np.sin(e1) * nu
    u2 = np.cos(e1 + np.deg2rad(45)) * h + np.sin(e1 + np.deg2rad(45)) * nu
    u3 = np.cos(e1 + np.deg2rad(35)) * h + np.sin(e1 + np.deg2rad(35)) * nu
    kp[6] = kp[5] + 0.03 * u1
    kp[7] = kp[6] + 0.02 * u2
    kp[8] = kp[7] + 0.02 * u3
    # Pinky spread away from the ring finger (ulnar, -l): positive abduction.
    kp[18:21] = kp[17] + (np.cos(0.2) * d - np.sin(0.2) * l) * np.array([[0.02], [0.04], [0.06]])
    J = k2j(kp)
    assert np.rad2deg(J["index_mcp_flexion"]) == pytest.approx(30.0, abs=1e-9)
    assert np.rad2deg(J["index_mcp_abduction"]) == pytest.approx(10.0, abs=1e-9)
    assert np.rad2deg(J["index_pip_flexion"]) == pytest.approx(45.0, abs=1e-9)
    assert np.rad2deg(J["index_dip_flexion"]) == pytest.approx(-10.0, abs=1e-9)
    assert J["pinky_mcp_abduction"] == pytest.approx(0.2, abs=1e-9)
    assert J["pinky_pip_flexion"] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(UnknownNameError, match="index_mcp_flexion"):
        J["index_flexion"]


def test_k2j_rejects_bad_input():
    with pytest.raises(InputError, match=r"\(\.\.\., 21, 3\)"):
        k2j(np.zeros((20, 3)))
    kp = np.array(MODEL.keypoints(MODEL.params()))
    kp[7] = np.nan
    with pytest.raises(InputError, match="NaN"):
        k2j(kp)


def test_palm_normal_is_unifucgrasp_formula_and_dorsal_for_a_right_hand():
    kp = np.array(MODEL.keypoints(MODEL.params()))
    p_palm, nu, l, d = palm_frame_np(kp)
    np.testing.assert_allclose(p_palm, kp[[0, 5, 9, 13, 17]].mean(0), atol=1e-15)
    n = np.cross(kp[13] - p_palm, kp[5] - p_palm)
    np.testing.assert_allclose(-n / np.linalg.norm(n), nu, atol=1e-15)
    # Base frame x is palmar: nu points the same way, n out of the back of the hand.
    assert nu[0] > 0.99
    np.testing.assert_allclose(np.stack([nu, l, d]) @ np.stack([nu, l, d]).T, np.eye(3), atol=1e-14)
    assert np.linalg.det(np.stack([nu, l, d], 1)) == pytest.approx(1.0)


def test_wrist_frame_is_rigid_and_equivariant():
    rng = np.random.default_rng(1)
    kp = MODEL.keypoints(HandParams(MODEL.random_angles(rng, 30), _rigid(rng, 30)))
    T = wrist_frame(kp)
    R = T[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    G = _rigid(rng, 1)[0]
    moved = kp @ G[:3, :3].T + G[:3, 3]
    np.testing.assert_allclose(wrist_frame(moved), G @ T, atol=1e-12)
    local, T2 = to_wrist_frame(moved)
    np.testing.assert_allclose(local[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(local[:, 5, 0], 0.0, atol=1e-12)  # index and pinky MCPs in the y-z plane
    np.testing.assert_allclose(local[:, 17, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(local[:, 5, 1] + local[:, 17, 1], 0.0, atol=1e-12)  # midpoint on z
    assert np.all(local[:, 1, 1] > 0)  # thumb CMC on the radial side (+y)


def test_wrist_frame_rejects_collinear_and_nan():
    kp = np.zeros((21, 3))
    kp[:, 2] = np.arange(21) * 0.01
    with pytest.raises(InputError, match="collinear"):
        wrist_frame(kp)
    with pytest.raises(InputError, match=r"\(21, 3\)"):
        wrist_frame(np.zeros((3, 21)))


def test_wrist_frame_against_the_mediapipe_files_frame():
    """The MediaPipe file is in a wrist frame of its own: z = wrist -> middle MCP, x normal to the wrist,
    index and *middle* MCPs. Ours (hands.keypoints) takes z to the index/pinky MCP midpoint and x
    normal to the wrist, index and *pinky* MCPs, so the distal axes agree closely and the frames differ
    by a roll about z, the arch of the palm. Measured: z 6.5 deg median (8.8 max), roll 18 deg (27)."""
    kp = np.load(shared_path("data", "human", "mediapipe_right_621.npz"))["keypoints"]
    T = wrist_frame(kp)
    np.testing.assert_allclose(T[:, :3, 3], 0.0, atol=1e-12)
    z_angle = np.rad2deg(np.arccos(np.clip(T[:, 2, 2], -1, 1)))
    x_angle = np.rad2deg(np.arccos(np.clip(T[:, 0, 0], -1, 1)))
    assert np.median(z_angle) < 9.0 and z_angle.max() < 12.0
    assert 10.0 < np.median(x_angle) < 25.0 and x_angle.max() < 32.0
    assert np.all(T[:, 0, 0] > 0.8) and np.all(T[:, 1, 1] > 0.8)  # same handedness and directions


def test_k2j_on_real_keypoints_is_finite_and_mostly_anatomical():
    kp = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))["keypoints_cam"]
    J = k2j(kp)
    assert np.all(np.isfinite(J.angles))
    inside = MODEL.within_limits(J.angles).all(axis=1)
    assert inside.mean() > 0.95  # measured 0.99: the DexMV hand is a MANO fit
