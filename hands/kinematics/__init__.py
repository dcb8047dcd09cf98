"""Kinematics beyond the Hand's numeric API: CasADi SX forward kinematics and Jacobians built from any
Pinocchio model (couplings included, fixed or free wrist), and their compiled C fast path.

    from hands.kinematics import symbolic_fk
    kin = symbolic_fk(hand, ["fftip", ("thtip", (0, 0, 0.01))], orientation_frames=["palm"], wrist="free")
    kin.jacobian_fn            # casadi.Function (x, T) -> (p, J), for CasADi problems
    fast = kin.compile()       # gcc-compiled, cached in ~/.cache/retarget or $RETARGET_CACHE_DIR
    p, J, R, J_w = fast(x, T_ref)
"""
from .codegen import (
    CKernel,
    CodegenError,
    CompiledKinematics,
    CompiledLibrary,
    cache_dir,
    compile_library,
    find_compiler,
)
from .symbolic import (
    WRIST_MODES,
    WRIST_VARIABLE_NAMES,
    FramePoint,
    KinematicTreeSX,
    SymbolicFK,
    angular_jacobian_sx,
    axis_angle_rotation_sx,
    batch_call,
    compose_wrist_pose,
    frame_placements_sx,
    joint_motion_sx,
    so3_exp_sx,
    symbolic_fk,
    wrist_pose_sx,
)

__all__ = [
    "symbolic_fk", "SymbolicFK", "FramePoint", "compose_wrist_pose", "WRIST_MODES", "WRIST_VARIABLE_NAMES",
    "CompiledKinematics", "CompiledLibrary", "CKernel", "CodegenError", "compile_library", "cache_dir",
    "find_compiler", "frame_placements_sx", "joint_motion_sx", "axis_angle_rotation_sx", "so3_exp_sx",
    "wrist_pose_sx", "angular_jacobian_sx", "batch_call", "KinematicTreeSX",
]
