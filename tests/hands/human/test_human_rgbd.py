"""RGB-D capture: depth rendering of the capsule hand, robust reads, back-projection, palm centre."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import shared_path
from hands.errors import InputError, UnknownNameError
from hands.human.fit import fit_hand_model
from hands.human.frames import palm_frame_np
from hands.human.model import CAPSULES, HandParams, HumanHandModel
from hands.human.render import project_points, ray_capsule_depth, render_depth
from hands.human.rgbd import _over_joint, backproject_keypoints, read_depth

MODEL = HumanHandModel()
K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
# Palm towards the camera (wrist x -> -z_cam), fingers up the image (wrist z -> -y_cam), 45 cm away.
R_CAM_WRIST = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
INCIDENT = [[c for c, (_, a, b, _) in enumerate(CAPSULES) if k in (a, b)] for k in range(21)]


def _poses(n, seed=5):
    """Moderate grasp-like poses: fingers within 30-40 % of their ranges, the thumb spread."""
    rng = np.random.default_rng(seed)
    lo, hi = MODEL.angle_limits.T
    for _ in range(n):
        a = rng.uniform(lo * 0.3, hi * 0.4)
        a[0:5] = np.deg2rad([15.0, -50.0, 0.0, 10.0, 10.0])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R_CAM_WRIST, [0.0, 0.08, 0.45]
        yield HandParams(a, T)


def _scene(p):
    kp = np.array(MODEL.keypoints(p))
    seg, rad = MODEL.capsules(p)
    depth, label = render_depth(seg, rad, K, 640, 480)
    uv = project_points(kp, K)
    return kp, depth, label, uv


def _observable(kp, uv, label, surface):
    """Ground truth: the keypoint's own capsules are what its pixel sees, over its joint."""
    seen = np.array([label[int(round(v)), int(round(u))] in INCIDENT[k] for k, (u, v) in enumerate(uv)])
    return seen & _over_joint(surface, kp, np.ones(21, bool), MODEL.capsule_radii)


def _segment_distance(p, a, b):
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.sum(ab * ab), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def test_ray_capsule_depth_against_marching():
    rng = np.random.default_rng(0)
    a, b = np.array([[0.01, -0.02, 0.4]]), np.array([[-0.02, 0.03, 0.45]])
    r = np.array([0.012])
    rays = np.concatenate([rng.normal(scale=0.08, size=(300, 2)), np.ones((300, 1))], axis=1)
    t = ray_capsule_depth(rays, a, b, r)[:, 0]
    ts = np.linspace(0.3, 0.6, 30001)  # 10 um steps along z
    for ray, t_hit in zip(rays, t):
        inside = _segment_distance(ts[:, None] * ray, a[0], b[0]) <= r[0]
        if inside.any():
            assert t_hit == pytest.approx(ts[np.argmax(inside)], abs=2e-5)
        else:
            assert np.isinf(t_hit)
    assert np.isfinite(t).sum() > 50
    # A capsule across the view: the depth on its axis is the axis depth minus the radius.
    depth, label = render_depth(np.array([[[-0.05, 0.0, 0.5], [0.05, 0.0, 0.5]]]), np.array([0.01]), K, 640, 480)
    assert depth[240, 320] == pytest.approx(0.49, abs=1e-12) and label[240, 320] == 0
    assert depth[0, 0] == 0 and label[0, 0] == -1


@pytest.mark.slow
def test_exact_depth_recovers_observable_keypoints_within_2mm():
    errs, obs = [], []
    for p in _poses(10):
        kp, depth, label, uv = _scene(p)
        res = backproject_keypoints(uv, depth, K)
        assert res.valid.all()
        errs.append(np.linalg.norm(res.positions - kp, axis=-1))
        obs.append(_observable(kp, uv, label, res.surface))
    errs, obs = np.array(errs), np.array(obs)
    assert obs.mean() > 0.9
    # Measured over these 10 poses: median 0.15 mm, max 0.16 mm; over 20 (bench) one keypoint of 400
    # observable ones is 7 mm off, its depth taken from a neighbour's misplaced capsule.
    assert np.median(errs[obs]) < 0.5e-3 and np.mean(errs[obs] < 2e-3) >= 0.99
    # Keypoints hidden behind their own bone are placed one model bone length from their parent.
    assert np.mean(errs < 2e-3) > 0.97


def test_surface_offset_modes():
    p = next(_poses(1, seed=7))
    kp, depth, label, uv = _scene(p)
    cap = backproject_keypoints(uv, depth, K)
    rad = backproject_keypoints(uv, depth, K, surface_offset="radius")
    skin = backproject_keypoints(uv, depth, K, surface_offset=0.0)
    e = lambda r: np.linalg.norm(r.positions - kp, axis=-1)  # noqa: E731
    assert np.median(e(cap)) < np.median(e(rad)) < np.median(e(skin))
    np.testing.assert_allclose(skin.positions, skin.surface)
    with pytest.raises(UnknownNameError, match="valid surface offsets: capsule, radius"):
        backproject_keypoints(uv, depth, K, surface_offset="sphere")


def test_noise_and_holes():
    """Gaussian depth noise sigma = 2 mm on the hand, 5 % of pixels dropped (0 = no reading)."""
    errs = []
    for i, p in enumerate(_poses(10)):
        kp, depth, _, uv = _scene(p)
        rng = np.random.default_rng(100 + i)
        noisy = depth + rng.normal(0.0, 0.002, depth.shape) * (depth > 0)
        noisy[rng.random(depth.shape) < 0.05] = 0.0
        res = backproject_keypoints(uv, noisy, K)
        errs.append(np.linalg.norm(res.positions - kp, axis=-1))
    errs = np.array(errs)
    # Measured over 20 poses: median 0.26 mm, p95 0.80 mm, p99 1.4 mm, 99.3 % within 2 mm.
    assert np.median(errs) < 0.6e-3 and np.percentile(errs, 95) < 1.5e-3 and np.mean(errs < 2e-3) > 0.95


def test_holes_edges_and_out_of_image():
    p = next(_poses(1, seed=11))
    kp, depth, _, uv = _scene(p)
    d = depth.copy()
    c, r = np.round(uv[8]).astype(int)
    d[r - 1:r + 2, c - 1:c + 2] = np.nan  # a 3x3 hole on the index tip: read around it
    res = backproject_keypoints(uv, d, K)
    assert res.valid[8] and np.linalg.norm(res.positions[8] - kp[8]) < 1e-3
    d[r - 4:r + 5, c - 4:c + 5] = 0.0  # the whole window empty
    res = backproject_keypoints(uv, d, K)
    assert not res.valid[8] and "hole" in res.reasons[8] and np.isnan(res.positions[8]).all()
    far = uv.copy()
    far[12] = [700.0, 100.0]
    res = backproject_keypoints(far, depth, K)
    assert not res.valid[12] and "outside the 640x480 image" in res.reasons[12]
    # A step edge: the pixel's own surface is read, neither the nearer nor the farther one.
    step = np.full((20, 20), 0.80)
    step[:, 10:] = 0.50
    z, ok, _ = read_depth(step, np.array([[9.4, 10.0], [10.4, 10.0]]), window=3)
    assert ok.all() and z[0] == pytest.approx(0.80) and z[1] == pytest.approx(0.50)


def test_palm_centre_normal_and_wrist_from_the_palm_plane():
    for p in _poses(3, seed=3):
        kp, depth, _, uv = _scene(p)
        res = backproject_keypoints(uv, depth, K)
        p_palm, nu, _, _ = palm_frame_np(kp)
        assert np.linalg.norm(res.palm_centre - p_palm) < 1.5e-3  # measured 0.84 mm (perspective)
        assert np.rad2deg(np.arccos(res.palm_normal @ -nu)) < 3.0
        d = depth.copy()
        c, r = np.round(uv[0]).astype(int)
        d[r - 6:r + 7, c - 6:c + 7] = 0.0  # no depth at the wrist (a sleeve, the image border)
        plain = backproject_keypoints(uv, d, K)
        assert not plain.valid[0]
        placed = backproject_keypoints(uv, d, K, wrist="palm_plane")
        assert placed.valid[0] and np.linalg.norm(placed.positions[0] - kp[0]) < 6e-3  # measured 4.0 mm


def test_bad_input():
    p = next(_poses(1))
    kp, depth, _, uv = _scene(p)
    with pytest.raises(InputError, match="millimetres; pass depth_scale=0.001"):
        backproject_keypoints(uv, depth * 1000, K)
    res = backproject_keypoints(uv, depth * 1000, K, depth_scale=0.001)
    assert np.nanmax(np.linalg.norm(res.positions - kp, axis=-1)) < 0.1
    with pytest.raises(InputError, match=r"pixels_uv must have shape \(21, 2\)"):
        backproject_keypoints(uv[:20], depth, K)
    with pytest.raises(InputError, match="intrinsics"):
        backproject_keypoints(uv, depth, K[:2])
    with pytest.raises(UnknownNameError, match="valid wrist modes: depth, palm_plane"):
        backproject_keypoints(uv, depth, K, wrist="palm")
    with pytest.raises(InputError, match=r"\(H, W\)"):
        backproject_keypoints(uv, depth[None], K)


def test_real_poses_from_dexmv():
    """The DexMV hand's fitted poses, in its own camera frame, rendered and recovered (f = 600 px)."""
    kp = np.load(shared_path("data", "human", "dexmv_relocate_mustard.npz"))["keypoints_cam"]
    frames = np.arange(0, 122, 15)
    fit = fit_hand_model(kp[frames], progress=False)
    model = HumanHandModel(template_bone_lengths=fit.bone_lengths, template_palm_angles=fit.palm_angles)
    errs, obs = [], []
    for t in range(len(frames)):
        p = HandParams(fit.angles[t], fit.T_world_wrist[t])
        truth = np.array(model.keypoints(p))
        seg, rad = model.capsules(p)
        depth, label = render_depth(seg, rad, K, 640, 480)
        uv = project_points(truth, K)
        res = backproject_keypoints(uv, depth, K, model=model)
        errs.append(np.linalg.norm(res.positions - truth, axis=-1))
        obs.append(_observable(truth, uv, label, res.surface))
    errs, obs = np.array(errs), np.array(obs)
    # The camera sees the back of this hand from 1.1 m while it grasps the bottle: a third of the
    # keypoints are hidden (behind the thumb, the bottle side of the fingers) and some of their errors
    # spread to neighbours placed from them. Measured: 68 % observable, 86 % of those within 2 mm
    # (median 0.76 mm); 59 % of all keypoints within 2 mm.
    assert obs.mean() > 0.5
    assert np.median(errs[obs]) < 1.5e-3 and np.mean(errs[obs] < 2e-3) > 0.75
