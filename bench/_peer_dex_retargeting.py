"""Runs dex-retargeting 0.5.0's position retargeting on given frames (executed by the peer's own venv).

Not part of retarget: bench/bench_mapping.py calls it with `.venv-peer/bin/python` (made by bench/peer_env.sh)
so both tools see the same vendor URDF, frames and link pairs in one run. Writes per-frame times (s), the
peer's keypoint errors (m, its own FK of its target links against its targets) and q.
"""
import sys
import time

import numpy as np
import yaml


def main(inp: str, out: str) -> None:
    from dex_retargeting.retargeting_config import RetargetingConfig

    z = np.load(inp, allow_pickle=True)
    cfg = yaml.safe_load(open(str(z["config"])))["retargeting"]
    cfg["urdf_path"] = str(z["urdf"])
    retargeting = RetargetingConfig.from_dict(cfg).build()
    opt = retargeting.optimizer
    robot = opt.robot
    indices = np.asarray(cfg["target_link_human_indices"])
    links = [robot.get_link_index(n) for n in cfg["target_link_names"]]
    k = z["keypoints"]
    T0 = z["T_world_root0"]
    # warm start the dummy free joint at the same initial root pose the retarget run starts from
    from pytransform3d import rotations

    retargeting.warm_start(T0[:3, 3], rotations.quaternion_from_matrix(T0[:3, :3]), is_mano_convention=False)
    times, errs, qs = [], [], []
    for t in range(len(k)):
        target = k[t, indices]
        tic = time.perf_counter()
        q = retargeting.retarget(target)
        times.append(time.perf_counter() - tic)
        robot.compute_forward_kinematics(q)
        p = np.array([robot.get_link_pose(i)[:3, 3] for i in links])
        errs.append(np.linalg.norm(p - target, axis=1))
        qs.append(q)
    np.savez(out, seconds=np.array(times), keypoint_error=np.array(errs), q=np.array(qs),
             joint_names=np.array(robot.dof_joint_names))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
