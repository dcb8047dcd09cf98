"""Reading MuJoCo MJCF hands into a :class:`~hands.robot.hand.Hand`.

Kinematics come from Pinocchio's MJCF parser (``pinocchio.buildModelFromMJCF``, which makes the top body the root
at the identity, as our convention wants), checked on load against MuJoCo's own forward kinematics. Everything
else is read from the model as MuJoCo compiles it (``mujoco.MjModel``), because pin 4.1's MJCF geometry parser
ignores ``<default>`` classes (geom ``pos`` and mesh ``scale`` given by a class are lost, e.g. Menagerie's
millimetre Shadow meshes and the Allegro's box offsets):

- collision geometry: every geom with a non-zero ``contype`` or ``conaffinity`` becomes a Coal object
  (sphere, capsule, cylinder, box, ellipsoid, or the mesh MuJoCo compiled, in its own frame);
- joint coupling: each active ``<equality><joint joint1 joint2 polycoef="c0 c1 0 0 0">`` is q1 = c1 · q2 + c0
  (MuJoCo's q − q_ref form with zero references); non-linear polynomials are a CouplingError;
- actuators: ``<actuator>`` on a joint or on a fixed tendon (Shadow's J0 = J1 + J2) become
  :class:`~hands.robot.description.Actuator` couplings (value = gear · Σ coef · q), kept as
  ``Hand.model_actuators``; a description without ``[[actuators]]`` uses them.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..arrays import read_only
from ..errors import CouplingError, ModelError
from .coupling import Coupling, MimicRelation
from .description import Actuator
from .description_io import as_description
from .hand import Hand

FK_CHECK_TOL = 1e-9


def _mujoco():
    import mujoco  # deferred: mujoco

    return mujoco


def compile_mjcf(path: str | Path):
    """The MuJoCo model of an MJCF file; a ModelError carries MuJoCo's message (e.g. a missing mesh)."""
    mujoco = _mujoco()
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"MJCF file not found: {path}")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise ModelError(f"MuJoCo could not compile {path}: {exc}") from None


def _name(m, kind, i: int) -> str:
    return _mujoco().mj_id2name(m, kind, i) or ""


def mjcf_joint_relations(m) -> tuple[MimicRelation, ...]:
    """Joint equalities of a compiled MuJoCo model as mimic relations q1 = c1 · q2 + c0."""
    mujoco = _mujoco()
    J = mujoco.mjtObj.mjOBJ_JOINT
    out = []
    for e in range(m.neq):
        if not m.eq_active0[e]:
            continue
        etype = int(m.eq_type[e])
        ename = _name(m, mujoco.mjtObj.mjOBJ_EQUALITY, e) or f"#{e}"
        if etype != int(mujoco.mjtEq.mjEQ_JOINT):
            raise ModelError(
                f"equality {ename}: only <equality><joint> couplings are supported in a hand model, got type "
                f"{mujoco.mjtEq(etype).name}"
            )
        j1, j2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
        c = np.array(m.eq_data[e][:5], dtype=float)
        if j2 < 0:
            raise CouplingError(f"equality {ename} locks joint {_name(m, J, j1)!r} to a constant; not supported")
        if np.any(np.abs(c[2:]) > 0):
            raise CouplingError(
                f"equality {ename}: joint {_name(m, J, j1)!r} = polynomial of {_name(m, J, j2)!r} with "
                f"polycoef {list(c)}; only linear couplings (c2 = c3 = c4 = 0) are supported"
            )
        out.append(MimicRelation(_name(m, J, j1), _name(m, J, j2), float(c[1]), float(c[0])))
    return tuple(out)


def mjcf_actuators(m) -> tuple:
    """Actuators of a compiled MuJoCo model as Actuator couplings (value = gear · Σ coef · q_joint)."""
    mujoco = _mujoco()
    J = mujoco.mjtObj.mjOBJ_JOINT
    out = []
    for a in range(m.nu):
        name = _name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"actuator{a}"
        trn, tid, gear = int(m.actuator_trntype[a]), int(m.actuator_trnid[a][0]), float(m.actuator_gear[a][0])
        if trn == int(mujoco.mjtTrn.mjTRN_JOINT):
            joints, coef = [_name(m, J, tid)], [gear]
        elif trn == int(mujoco.mjtTrn.mjTRN_TENDON):
            adr, num = int(m.tendon_adr[tid]), int(m.tendon_num[tid])
            if any(int(m.wrap_type[w]) != int(mujoco.mjtWrap.mjWRAP_JOINT) for w in range(adr, adr + num)):
                raise ModelError(f"actuator {name!r} drives a spatial tendon; only fixed (joint) tendons are supported")
            joints = [_name(m, J, int(m.wrap_objid[w])) for w in range(adr, adr + num)]
            coef = [gear * float(m.wrap_prm[w]) for w in range(adr, adr + num)]
        else:
            raise ModelError(f"actuator {name!r} has transmission {mujoco.mjtTrn(trn).name}; joint or tendon expected")
        # ctrlrange is a range of actuator values only for position servos (force = kp·(ctrl − length))
        servo = (int(m.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
                 and np.isclose(m.actuator_biasprm[a][1], -m.actuator_gainprm[a][0]))
        rng = tuple(float(x) for x in m.actuator_ctrlrange[a]) if (servo and m.actuator_ctrllimited[a]) else None
        out.append(Actuator(name, tuple(joints), read_only(coef), rng))
    return tuple(out)


def _coal_geometry(m, g: int):
    import coal  # deferred: coal

    mujoco = _mujoco()
    t, s = int(m.geom_type[g]), m.geom_size[g]
    G = mujoco.mjtGeom
    if t == int(G.mjGEOM_SPHERE):
        return coal.Sphere(float(s[0])), ""
    if t == int(G.mjGEOM_CAPSULE):
        return coal.Capsule(float(s[0]), 2.0 * float(s[1])), ""
    if t == int(G.mjGEOM_CYLINDER):
        return coal.Cylinder(float(s[0]), 2.0 * float(s[1])), ""
    if t == int(G.mjGEOM_BOX):
        return coal.Box(*(2.0 * np.asarray(s[:3], float))), ""
    if t == int(G.mjGEOM_ELLIPSOID):
        return coal.Ellipsoid(*np.asarray(s[:3], float)), ""
    if t == int(G.mjGEOM_MESH):
        k = int(m.geom_dataid[g])
        va, vn, fa, fn = int(m.mesh_vertadr[k]), int(m.mesh_vertnum[k]), int(m.mesh_faceadr[k]), int(m.mesh_facenum[k])
        V = np.array(m.mesh_vert[va:va + vn], dtype=float)
        F = np.array(m.mesh_face[fa:fa + fn], dtype=int)
        bvh = coal.BVHModelOBBRSS()
        bvh.beginModel(len(F), len(V))
        bvh.addVertices(V)
        bvh.addTriangles(F)
        bvh.endModel()
        return bvh, _name(m, mujoco.mjtObj.mjOBJ_MESH, k)
    raise ModelError(f"collision geom {_name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or g} has unsupported type "
                     f"{mujoco.mjtGeom(t).name}")


def mjcf_collision_model(m, model: pin.Model) -> pin.GeometryModel:
    """Coal collision objects of every colliding MuJoCo geom, attached to the Pinocchio frame of its body."""
    mujoco = _mujoco()
    gm = pin.GeometryModel()
    for g in range(m.ngeom):
        if not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue
        body = _name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g]))
        if int(m.geom_bodyid[g]) == 0 or not model.existFrame(body):
            raise ModelError(f"collision geom #{g} sits on body {body or '<world>'!r}, which is not part of the hand")
        fid = model.getFrameId(body)
        frame = model.frames[fid]
        w, x, y, z = m.geom_quat[g]
        local = pin.SE3(pin.Quaternion(float(w), float(x), float(y), float(z)).matrix(), np.array(m.geom_pos[g], float))
        geometry, mesh = _coal_geometry(m, g)
        name = _name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"{body}_geom{g}"
        obj = pin.GeometryObject(name, frame.parentJoint, fid, frame.placement * local, geometry)
        if mesh:
            obj.meshPath = mesh
        gm.addGeometryObject(obj)
    return gm


def _check_fk(m, model: pin.Model, path: Path) -> None:
    """Pinocchio's MJCF kinematics must equal MuJoCo's (relative to the root body) or the load fails."""
    mujoco = _mujoco()
    data, d = model.createData(), mujoco.MjData(m)
    names = [model.names[i] for i in range(1, model.njoints)]
    adr = [int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]) for n in names]
    lo = np.where(np.isfinite(model.lowerPositionLimit), model.lowerPositionLimit, -1.0)
    hi = np.where(np.isfinite(model.upperPositionLimit), model.upperPositionLimit, 1.0)
    root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, model.frames[1].name)
    for q in (np.zeros(model.nq), lo + np.random.default_rng(7).random(model.nq) * (hi - lo)):
        d.qpos[:] = m.qpos0
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        R0, p0 = d.xmat[root].reshape(3, 3), d.xpos[root]
        for b in range(1, m.nbody):
            bn = _name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            M = data.oMf[model.getFrameId(bn)]
            err = max(np.abs(M.translation - R0.T @ (d.xpos[b] - p0)).max(),
                      np.abs(M.rotation - R0.T @ d.xmat[b].reshape(3, 3)).max())
            if err > FK_CHECK_TOL:
                raise ModelError(f"{path}: Pinocchio's MJCF kinematics differ from MuJoCo's at body {bn!r} by "
                                 f"{err:.3g}; this MJCF uses a feature the loader does not handle")


def load_mjcf(
    path: str | Path,
    *,
    name: str | None = None,
    side: str | None = None,
    description=None,
) -> Hand:
    """Load an MJCF hand (one tree of bodies with hinge/slide joints) into a :class:`Hand`."""
    mujoco = _mujoco()
    path = Path(path)
    m = compile_mjcf(path)
    bad = [_name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}" for j in range(m.njnt)
           if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))]
    if bad:
        raise ModelError(f"{path}: only hinge/slide joints are supported in a hand, got free/ball joints {bad}")
    unnamed = [j for j in range(m.njnt) if not _name(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
    unnamed += [b for b in range(1, m.nbody) if not _name(m, mujoco.mjtObj.mjOBJ_BODY, b)]
    if unnamed:
        raise ModelError(f"{path}: every joint and body of a hand must have a name (the toolkit refers to them)")
    tops = [_name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, m.nbody) if m.body_parentid[b] == 0]
    if len(tops) != 1:
        raise ModelError(f"{path}: a hand is one tree of bodies under the worldbody, found top bodies {tops}")
    if np.any(m.qpos0 != 0):
        raise ModelError(f"{path}: joints with a non-zero reference (ref=...) are not supported")
    try:
        model = pin.buildModelFromMJCF(str(path))
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"Pinocchio could not load {path}: {exc}") from None
    _check_fk(m, model, path)
    collision = mjcf_collision_model(m, model)
    joint_names = tuple(model.names[i] for i in range(1, model.njoints))
    coupling = Coupling.from_mimic(joint_names, mjcf_joint_relations(m))
    name = name or ET.parse(path).getroot().get("model") or path.stem
    if side is None:
        side = "left" if "left" in (name + " " + path.name).lower() else "right"
    hand = Hand(
        model, collision, coupling, name=name, side=side, root_link=model.frames[1].name, source=str(path),
        source_format="mjcf", model_actuators=mjcf_actuators(m),
    )
    if description is None:
        return hand
    return hand.with_description(as_description(description))


__all__: Sequence[str] = ["load_mjcf", "compile_mjcf", "mjcf_joint_relations", "mjcf_actuators", "mjcf_collision_model"]
