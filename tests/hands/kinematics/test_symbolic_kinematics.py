"""CasADi symbolic kinematics (hands.kinematics): FK == Pinocchio, Jacobians == finite differences,
compiled == SX, for a synthetic hand (always) and every vendor / built-in hand available."""
from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from _robot_support import VENDOR_URDFS
from conftest import SHARED, shared_path
from hands.errors import CouplingError, HandsError, InputError, ModelError, UnknownNameError
from hands.kinematics import (
    CodegenError,
    compose_wrist_pose,
    so3_exp_sx,
    symbolic_fk,
    wrist_pose_sx,
)
from hands.robot import Coupling, load_urdf

FK_TOL = 1e-10  # m (and rotation entries)
FD_TOL = 1e-6
FD_STEP = 1e-6
COMPILED_TOL = 1e-12

# Revolute joints about x (mimic), y, z, -z and an unaligned axis; prismatic along y and an unaligned axis;
# a chained mimic with offsets; a fixed joint carrying a frame; rotated joint origins everywhere.
SYNTH_URDF = """<?xml version="1.0"?>
<robot name="synthetic_hand">
  <link name="base_link"><collision><geometry><box size="0.05 0.05 0.02"/></geometry></collision></link>
  <link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/><link name="f"/>
  <link name="g"/><link name="g_tip"/><link name="h"/>
  <joint name="j_rz" type="revolute"><parent link="base_link"/><child link="a"/>
    <origin xyz="0.01 0.02 0.03" rpy="0.1 -0.2 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1.2" effort="1" velocity="1"/></joint>
  <joint name="j_unal" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0.04 0.0 0.01" rpy="0.5 0.1 -0.4"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-0.5" upper="1.5" effort="1" velocity="1"/></joint>
  <joint name="j_py" type="prismatic"><parent link="b"/><child link="c"/>
    <origin xyz="0.0 0.03 0.0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.02" effort="1" velocity="1"/></joint>
  <joint name="j_punal" type="prismatic"><parent link="c"/><child link="d"/>
    <origin xyz="0.01 0.01 0.02" rpy="-0.3 0.2 0.1"/><axis xyz="0.48 0.6 0.64"/>
    <limit lower="-0.01" upper="0.03" effort="1" velocity="1"/></joint>
  <joint name="j_mimic" type="revolute"><parent link="d"/><child link="e"/>
    <origin xyz="0.02 0 0.015" rpy="0 0.3 0"/><axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
    <mimic joint="j_unal" multiplier="0.7" offset="0.1"/></joint>
  <joint name="j_mimic2" type="revolute"><parent link="e"/><child link="f"/>
    <origin xyz="0.025 0.005 0" rpy="0.2 0 0.1"/><axis xyz="0 -1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
    <mimic joint="j_mimic" multiplier="-1.3" offset="-0.05"/></joint>
  <joint name="j_ry" type="revolute"><parent link="base_link"/><child link="g"/>
    <origin xyz="-0.02 0.01 0.05" rpy="0 0 1.0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="g_tip_fixed" type="fixed"><parent link="g"/><child link="g_tip"/>
    <origin xyz="0.0 0.0 0.04" rpy="0.3 0.2 0.1"/></joint>
  <joint name="j_neg" type="revolute"><parent link="g_tip"/><child link="h"/>
    <origin xyz="0.01 0 0.02" rpy="0 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
"""


def _builtin_names() -> tuple[list[str], str]:
    """'name:side' of every built-in hand, or an empty list and why (the module is written in parallel)."""
    try:
        from hands.robot import builtin
    except ImportError as exc:
        return [], f"hands.robot.builtin not importable yet: {exc}"
    names = getattr(builtin, "BUILTIN_NAMES", None)
    if names is None or not hasattr(builtin, "build"):
        return [], "hands.robot.builtin has no BUILTIN_NAMES / build(name, side)"
    sides = getattr(builtin, "SIDES", ("right",))
    return [f"{n}:{s}" for n in names for s in sides], ""


_BUILTIN, _BUILTIN_WHY = _builtin_names()
HAND_IDS = ["synthetic"] + [f"vendor:{k}" for k in VENDOR_URDFS] + (
    [f"builtin:{n}" for n in _BUILTIN] or ["builtin:none"]
)


@lru_cache(maxsize=None)
def _load(hand_id: str):
    kind, _, name = hand_id.partition(":")
    if kind == "synthetic":
        return load_urdf(xml=SYNTH_URDF)
    if kind == "vendor":
        return load_urdf(SHARED / "data" / "hands" / VENDOR_URDFS[name])
    from hands.robot import builtin

    base, _, side = name.partition(":")
    return builtin.build(base, side)


@pytest.fixture(scope="module", params=HAND_IDS)
def hand(request):
    hand_id = request.param
    if hand_id.startswith("vendor:"):
        shared_path("data", "hands", VENDOR_URDFS[hand_id.split(":")[1]])
    if hand_id == "builtin:none":
        pytest.skip(f"no built-in hands to test: {_BUILTIN_WHY}")
    return _load(hand_id)


def _random_pose(rng) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.exp3(rng.normal(size=3))
    T[:3, 3] = rng.uniform(-0.5, 0.5, 3)
    return T


def _leaf_frames(hand, limit: int = 10) -> list[str]:
    """Body frames on joints without child joints (the fingertip-ish links)."""
    m = hand.model
    parents = set(m.parents[1:])
    leaves = [f.name for f in m.frames
              if f.type == pin.FrameType.BODY and f.parentJoint not in parents and f.parentJoint > 0]
    return leaves[:limit]


def _pin_points(hand, q_full, frames, offsets, T):
    """World positions of frame-attached points by Pinocchio (Hand.fk)."""
    Tf = hand.fk(q_full, frames, T)
    return np.einsum("...kij,kj->...ki", Tf[..., :3, :3], offsets) + Tf[..., :3, 3]


# ---------------------------------------------------------------------------------------------- FK
def test_fk_matches_pinocchio(hand):
    rng = np.random.default_rng(1)
    frames = list(hand.link_names)
    offsets = rng.uniform(-0.02, 0.02, (len(frames), 3))
    pts = list(zip(frames, offsets))
    n = 40
    q_ind = hand.lower_independent + rng.random((n, hand.n_independent)) * (hand.upper_independent - hand.lower_independent)
    q_full = hand.coupling.expand(q_ind)  # coupled joints may leave their limits: irrelevant for FK
    T = _random_pose(rng)

    kin = symbolic_fk(hand, pts, orientation_frames=frames, wrist="fixed")
    assert kin.n_var == hand.n_independent
    err_p = np.abs(kin.positions(q_ind, T) - _pin_points(hand, q_full, frames, offsets, T)).max()
    R, _ = kin.orientations(q_ind, T)
    err_R = np.abs(R - hand.fk(q_full, frames, T)[..., :3, :3]).max()
    assert err_p < FK_TOL and err_R < FK_TOL, (err_p, err_R)

    # every movable joint free (coupling ignored): the variable is the full joint vector
    full = symbolic_fk(hand, pts, wrist="fixed", independent=False)
    assert full.variable_names == hand.joint_names
    q_any = hand.lower + rng.random((n, hand.n_joints)) * (hand.upper - hand.lower)
    assert np.abs(full.positions(q_any, T) - _pin_points(hand, q_any, frames, offsets, T)).max() < FK_TOL

    # free wrist: x = [q_ind, δt, δθ] around T_ref equals Pinocchio at T_world_wrist = compose(T_ref, δ)
    free = symbolic_fk(hand, pts, orientation_frames=frames, wrist="free")
    deltas = np.vstack([np.zeros(6), 1e-9 * rng.normal(size=6), rng.normal(scale=[0.1] * 3 + [1.0] * 3, size=(n - 2, 6))])
    X = np.hstack([q_ind, deltas])
    P = free.positions(X, T)
    R, _ = free.orientations(X, T)
    for t in range(n):
        T_ww = compose_wrist_pose(T, deltas[t])
        assert np.abs(P[t] - _pin_points(hand, q_full[t], frames, offsets, T_ww)).max() < FK_TOL
        assert np.abs(R[t] - hand.fk(q_full[t], frames, T_ww)[:, :3, :3]).max() < FK_TOL


# ---------------------------------------------------------------------------------------------- Jacobians
def _fd_columns(f, x, h=FD_STEP):
    """Central differences of f (returning an array) along each coordinate of x: (..., n)."""
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def test_jacobians_match_finite_differences_and_pinocchio(hand):
    rng = np.random.default_rng(2)
    frames = _leaf_frames(hand, 16) + [hand.root_link]
    offsets = rng.uniform(-0.02, 0.02, (len(frames), 3))
    orient = frames[:4]
    kin = symbolic_fk(hand, list(zip(frames, offsets)), orientation_frames=orient, wrist="free")
    nq = hand.n_independent
    T_ref = _random_pose(rng)

    def pin_points(x):
        return _pin_points(hand, hand.coupling.expand(x[:nq]), frames, offsets, compose_wrist_pose(T_ref, x[nq:]))

    def pin_rot(x):
        return hand.fk(hand.coupling.expand(x[:nq]), orient, compose_wrist_pose(T_ref, x[nq:]))[:, :3, :3]

    for trial in range(3):
        q_ind = hand.lower_independent + rng.uniform(0.05, 0.95, nq) * (hand.upper_independent - hand.lower_independent)
        delta = np.zeros(6) if trial == 0 else rng.normal(scale=[0.05] * 3 + [0.5] * 3)
        x = np.concatenate([q_ind, delta])
        p, J = kin.positions_jacobian(x, T_ref)
        assert np.all(np.isfinite(J))
        J_fd = _fd_columns(pin_points, x)  # (k, 3, n_var)
        assert np.abs(J - J_fd).max() < FD_TOL, np.abs(J - J_fd).max()

        # the geometric joint columns equal CasADi's own AD of the position expression
        J_ad = np.asarray(ca.Function("ad", [kin.x, kin.T], [ca.jacobian(kin.p, kin.x)])(x, T_ref))
        assert np.abs(J.reshape(J_ad.shape) - J_ad).max() < 1e-12

        R, J_w = kin.orientations(x, T_ref)
        R0 = pin_rot(x)

        def rot_increment(xx):  # log(R(xx) R(x)ᵀ): world-frame rotation vector of the change
            return np.stack([pin.log3(Ri @ R0i.T) for Ri, R0i in zip(pin_rot(xx), R0)])

        J_w_fd = _fd_columns(rot_increment, x)
        assert np.abs(J_w - J_w_fd).max() < FD_TOL, np.abs(J_w - J_w_fd).max()

        if trial == 0:
            # at δ = 0 the joint columns are Pinocchio's own LOCAL_WORLD_ALIGNED Jacobians (times A), and the
            # wrist rotation, taken about the wrist origin, is Pinocchio's world-origin twist shifted by t_ref
            q_full = hand.coupling.expand(q_ind)
            J_pin = hand.jacobians(q_full, frames, T_ref, independent=True, wrist=True)
            # offsets move with the frame: v_point = v_origin + ω × r with r = R_world_frame · offset
            r = np.einsum("kij,kj->ki", hand.fk(q_full, frames, T_ref)[:, :3, :3], offsets)
            S_r = np.stack([_skew(v) for v in r])
            v_pt = J_pin[:, :3, :nq] - np.einsum("kij,kjn->kin", S_r, J_pin[:, 3:, :nq])
            assert np.abs(J[:, :, :nq] - v_pt).max() < FK_TOL
            assert np.abs(J[:, :, nq:nq + 3] - np.eye(3)).max() < FK_TOL
            rot_cols = J_pin[:, :3, nq + 3:] - S_r + _skew(T_ref[:3, 3])[None]
            assert np.abs(J[:, :, nq + 3:] - rot_cols).max() < FK_TOL
            Jw_pin = hand.jacobians(hand.coupling.expand(q_ind), orient, T_ref, independent=True, wrist=True)[:, 3:]
            assert np.abs(J_w - Jw_pin).max() < FK_TOL


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


# ---------------------------------------------------------------------------------------------- compiled
@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("casadi_cache")


def test_compiled_equals_sx(hand, cache):
    rng = np.random.default_rng(3)
    frames = _leaf_frames(hand, 5)  # compile time grows with the kernel; 5 points exercise every code path
    pts = [(f, rng.uniform(-0.01, 0.01, 3)) for f in frames]
    kin = symbolic_fk(hand, pts, orientation_frames=[hand.root_link, frames[0]], wrist="free")
    fast = kin.compile(cache_dir=cache)
    assert fast.backend == "compiled", fast.fallback_reason
    n = 25
    X = np.hstack([
        hand.lower_independent + rng.random((n, hand.n_independent)) * (hand.upper_independent - hand.lower_independent),
        rng.normal(scale=0.3, size=(n, 6)),
    ])
    T_ref = _random_pose(rng)
    p_sx, J_sx = kin.positions_jacobian(X, T_ref)
    R_sx, Jw_sx = kin.orientations(X, T_ref)
    want = [p_sx.reshape(n, -1), J_sx.reshape(n, 3 * kin.n_points, -1), R_sx, Jw_sx.reshape(n, 3 * kin.n_frames, -1)]
    for t in range(n):
        got = fast(X[t], T_ref)
        for g, w in zip(got, want):
            assert np.abs(g - w[t]).max() < COMPILED_TOL
        assert not got[1].flags.writeable
    for g, w in zip(fast.batch(X, T_ref), want):
        assert g.shape == w.shape and np.abs(g - w).max() < COMPILED_TOL
    # the casadi.external functions (for CasADi graphs) agree too
    p_ext, J_ext = fast.jacobian_fn(X[0], T_ref)
    assert np.abs(np.asarray(p_ext).ravel() - want[0][0]).max() < COMPILED_TOL
    assert np.abs(np.asarray(J_ext) - want[1][0]).max() < COMPILED_TOL


def test_compile_cache_and_env(tmp_path, monkeypatch):
    hand = _load("synthetic")
    monkeypatch.setenv("RETARGET_CACHE_DIR", str(tmp_path))
    kin = symbolic_fk(hand, ["f", "h"], wrist="free")
    first = kin.compile()
    assert first.backend == "compiled" and first.library.compiled_now
    assert first.library.path.parent == tmp_path / "casadi" and first.library.source.is_file()
    again = symbolic_fk(hand, ["f", "h"], wrist="free").compile()
    assert not again.library.compiled_now and again.library.path == first.library.path
    other = symbolic_fk(hand, [("f", (0.01, 0, 0)), "h"], wrist="free").compile()
    assert other.library.key != first.library.key


def test_no_compiler_falls_back_visibly(tmp_path):
    hand = _load("synthetic")
    kin = symbolic_fk(hand, ["f", "h"], orientation_frames=["e"], wrist="free")
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        slow = kin.compile(cache_dir=tmp_path, compiler="/nonexistent/cc")
    assert slow.backend == "sx" and "no C compiler" in slow.fallback_reason
    fast = kin.compile(cache_dir=tmp_path)
    x = np.linspace(-0.3, 0.4, kin.n_var)
    for a, b in zip(slow(x), fast(x)):
        assert np.abs(a - b).max() < COMPILED_TOL
    X = np.stack([x, 0.5 * x, -x])
    for a, b in zip(slow.batch(X), fast.batch(X)):
        assert np.abs(a - b).max() < COMPILED_TOL
    with pytest.raises(CodegenError, match="no C compiler"):
        kin.compile(cache_dir=tmp_path, compiler="/nonexistent/cc", fallback=False)


# ---------------------------------------------------------------------------------------------- pieces
def test_so3_exp_matches_pinocchio_and_is_smooth_at_zero():
    w = ca.SX.sym("w", 3)
    R = so3_exp_sx(w)
    f = ca.Function("f", [w], [R, ca.jacobian(ca.vec(R), w)])
    rng = np.random.default_rng(4)
    for v in [np.zeros(3), np.array([1e-9, 0, 0]), np.array([3e-4, -2e-4, 1e-4]), *rng.normal(size=(5, 3)),
              np.array([0, 0, np.pi - 1e-6])]:
        Rv, dR = f(v)
        assert np.abs(np.asarray(Rv) - pin.exp3(v)).max() < 1e-14
        dR_fd = _fd_columns(lambda u: pin.exp3(u).ravel(order="F"), v)
        assert np.all(np.isfinite(np.asarray(dR)))
        assert np.abs(np.asarray(dR) - dR_fd).max() < FD_TOL
    # at w = 0, ∂R/∂w_j = [e_j]×
    _, dR0 = f(np.zeros(3))
    for j in range(3):
        assert np.abs(np.asarray(dR0)[:, j].reshape(3, 3, order="F") - _skew(np.eye(3)[j])).max() < 1e-15


def test_wrist_pose_sx_matches_compose_wrist_pose():
    rng = np.random.default_rng(5)
    T_ref = _random_pose(rng)
    d = rng.normal(size=6)
    T = ca.SX.sym("T", 4, 4)
    dt, dth = ca.SX.sym("dt", 3), ca.SX.sym("dth", 3)
    R, t = wrist_pose_sx(T, dt, dth)
    Rv, tv = ca.Function("w", [T, dt, dth], [R, t])(T_ref, d[:3], d[3:])
    T_num = compose_wrist_pose(T_ref, d)
    assert np.abs(np.asarray(Rv) - T_num[:3, :3]).max() < 1e-14
    assert np.abs(np.asarray(tv).ravel() - T_num[:3, 3]).max() < 1e-15


def test_bare_model_with_prismatic_x_z_and_coupling():
    model = pin.Model()
    M = pin.SE3(pin.exp3(np.array([0.1, 0.2, -0.3])), np.array([0.01, 0.02, 0.03]))
    j1 = model.addJoint(0, pin.JointModelPX(), M, "px")
    j2 = model.addJoint(j1, pin.JointModelRX(), M, "rx")
    j3 = model.addJoint(j2, pin.JointModelPZ(), M, "pz")
    j4 = model.addJoint(j3, pin.JointModelRevoluteUnaligned(np.array([0.0, 0.6, 0.8])), M, "ru")
    for j in (j1, j2, j3, j4):
        model.addJointFrame(j, -1)
    model.addFrame(pin.Frame("tip", j4, model.nframes - 1, M, pin.FrameType.OP_FRAME))
    data = model.createData()
    coup = Coupling(("px", "rx", "pz", "ru"), ("px", "rx", "ru"),
                    np.array([[1, 0, 0], [0, 1, 0], [0.5, 0, 0.2], [0, 0, 1]]), np.array([0, 0, 0.01, 0]))
    kin = symbolic_fk(model, ["tip", "pz"], orientation_frames=["tip"], coupling=coup)
    rng = np.random.default_rng(6)
    for _ in range(10):
        qi = rng.normal(size=3)
        q = coup.expand(qi)
        pin.framesForwardKinematics(model, data, q)
        want = np.stack([data.oMf[model.getFrameId(f)].translation for f in ("tip", "pz")])
        assert np.abs(kin.positions(qi) - want).max() < FK_TOL
        R, _ = kin.orientations(qi)
        assert np.abs(R[0] - data.oMf[model.getFrameId("tip")].rotation).max() < FK_TOL
        _, J = kin.positions_jacobian(qi)
        J_fd = _fd_columns(lambda u: kin.positions(u), qi)
        assert np.abs(J - J_fd).max() < FD_TOL


# ---------------------------------------------------------------------------------------------- errors
def test_bad_input_raises_one_clear_error():
    hand = _load("synthetic")
    with pytest.raises(UnknownNameError, match="unknown frame 'nope'.*base_link"):
        symbolic_fk(hand, ["nope"])
    with pytest.raises(UnknownNameError, match="unknown wrist mode 'floating'.*fixed, free"):
        symbolic_fk(hand, ["f"], wrist="floating")
    with pytest.raises(InputError, match="millimetres"):
        symbolic_fk(hand, [("f", (12.0, 0.0, 0.0))])
    with pytest.raises(InputError, match="offset"):
        symbolic_fk(hand, [("f", (0.0, np.nan, 0.0))])
    with pytest.raises(InputError, match="at least one"):
        symbolic_fk(hand, [])
    kin = symbolic_fk(hand, ["f"], wrist="free")
    with pytest.raises(InputError, match=r"shape \(12,\).*wrist_drz"):
        kin.positions(np.zeros(6))
    with pytest.raises(InputError, match="NaN"):
        kin.positions(np.full(12, np.nan))
    with pytest.raises(InputError, match="proper rotation"):
        kin.positions(np.zeros(12), 2 * np.eye(4))
    with pytest.raises(InputError, match="wrist_delta given"):
        symbolic_fk(hand, ["f"]).x_from_q(np.zeros(6), np.zeros(6))
    with pytest.raises(CouplingError, match="coupling joints"):
        symbolic_fk(hand.model, ["f"], coupling=Coupling.identity(["a", "b"]))
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    model.addJointFrame(1, -1)
    with pytest.raises(ModelError, match="JointModelSpherical.*supported: JointModelRX"):
        symbolic_fk(model, ["ball"])


def test_compiled_bad_input(cache):
    kin = symbolic_fk(_load("synthetic"), ["f"])
    fast = kin.compile(cache_dir=cache)
    with pytest.raises(InputError, match=r"shape \(6,\)"):
        fast(np.zeros(5))
    with pytest.raises(InputError, match="NaN"):
        fast(np.array([0, 0, np.nan, 0, 0, 0]))
    with pytest.raises(InputError, match=r"\(4,4\)"):
        fast(np.zeros(6), np.eye(3))
    with pytest.raises(InputError, match=r"\(N, 6\)"):
        fast.batch(np.zeros(6))
    assert issubclass(CodegenError, HandsError)


def test_batch_call_serial_thread_and_single_agree():
    from hands.kinematics import batch_call

    hand = _load("synthetic")
    kin = symbolic_fk(hand, ["f", "h", ("d", (0.01, 0.0, -0.01))], orientation_frames=["f"], wrist="free")
    rng = np.random.default_rng(7)
    X = rng.normal(scale=0.5, size=(9, kin.n_var))
    T = _random_pose(rng)
    serial = batch_call(kin.jacobian_fn, X, T)
    thread = batch_call(kin.jacobian_fn, X, T, parallelization="thread")
    for t in range(len(X)):
        p, J = (np.asarray(o) for o in kin.jacobian_fn.call([X[t], T]))
        assert np.array_equal(serial[0][t], p) and np.array_equal(serial[1][t], J)
        assert np.array_equal(thread[0][t], p) and np.array_equal(thread[1][t], J)
    with pytest.raises(InputError, match=r"\(N, 12\)"):
        batch_call(kin.jacobian_fn, X[:, :5], T)


def test_large_sources_compile_with_the_fast_flags_and_agree(tmp_path, monkeypatch):
    from hands.kinematics import codegen

    assert codegen.compile_flags(codegen.LARGE_SOURCE_BYTES - 1) == codegen.CFLAGS
    assert codegen.compile_flags(codegen.LARGE_SOURCE_BYTES) == codegen.CFLAGS_LARGE
    hand = _load("synthetic")
    kin = symbolic_fk(hand, ["f", "h"], orientation_frames=["e"], wrist="free")
    small = kin.compile(cache_dir=tmp_path)
    monkeypatch.setattr(codegen, "LARGE_SOURCE_BYTES", 0)  # this small kernel now counts as large
    large = kin.compile(cache_dir=tmp_path)
    assert large.library.compiled_now and large.library.key != small.library.key  # the flags are in the key
    x = np.linspace(-0.3, 0.4, kin.n_var)
    for a, b in zip(small(x), large(x)):
        assert np.abs(a - b).max() < COMPILED_TOL
