"""Map human keypoints onto a robot hand (keypoint optimisation with rule A, B or C).

KEYPOINTS is a (21,3) or (T,21,3) array in metres (.npy, .npz with key `keypoints` or --key, .json). With
--object the robot is kept out of the object's convex hull (penalty) and the captured targets are corrected
first (the hand shifted out of the object where its capture is misregistered, its skin in the object; fingertips
lifted onto the surface; --no-contact-targets leaves them as
captured); --object-pose gives its pose, one (4,4) / (3,4) or one per frame. --json prints one summary object; --out writes q (T,n), T_world_wrist (T,4,4),
keypoint_error (T,K), converged (T,), rule and hand to exactly that .npz path (it must end in .npz; it is written
atomically, chunk by chunk, and never replaces an input). Long sequences are mapped in chunks of --chunk frames
(bounded memory; each chunk starts cold, so the warm start and --smoothness restart there) with a progress bar on
stderr (off with --quiet or when stderr is not a terminal). --missing keep maps sequences with occluded (NaN)
keypoints: those frames are reported as skipped. Outlier keypoints (tracking glitches) are refused unless
--outliers drop, which skips those frames the same way.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys

import numpy as np

from hands.fileio import NpzStream
from retarget.commands import refine
from retarget.commands._args import (
    SCALE_RANGE,
    CommandInterrupted,
    frames_arg,
    number,
    out_path,
    pose_file,
    progress,
    read_pose_arg,
    scale_arg,
    select_frames,
)
from retarget.commands.refine import add_refine_options
from retarget.errors import RetargetError

# (the mapping and the hand, keypoint and mesh loaders are imported by run: every `retarget` command builds this
# command's parser, and their imports (SciPy's optimisers, trimesh, Pinocchio, CasADi) are ~0.9 s of CPU a process)

CHUNK_FRAMES = 5000  # ~11 MB of solver state per chunk: memory stays flat however long the sequence
SCALE_SAMPLE = 10000  # frames the scale is resolved on (all of them in shorter sequences)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("keypoints", help="keypoints file: (21,3) or (T,21,3), metres")
    p.add_argument("--hand", required=True, help="built-in hand name, or a hand description .toml / URDF path")
    p.add_argument("--side", choices=["right", "left"],
                   help="robot hand side (default: the description's; right for a built-in name)")
    p.add_argument("--description", help="with --hand URDF/MJCF: the hand description .toml of that model")
    p.add_argument("--rule", default="C", help="A, B, C or a rule named in the hand description (default C)")
    p.add_argument("--method", default="optimise", choices=["optimise", "linear"],
                   help="keypoint optimisation (default) or the linear joint-space map q = M·θ")
    p.add_argument("--mapping", help="with --method linear: a calibrated mapping .toml (default: the hand's)")
    p.add_argument("--wrist", default="auto", choices=["auto", "fixed", "free"],
                   help="auto (default): fixed unless the hand's thumb cannot stand where a human's does")
    p.add_argument("--scale", default="auto", type=scale_arg,
                   help=f"human-to-robot scale: a number in {SCALE_RANGE[0]:g}..{SCALE_RANGE[1]:g}, 'auto' or 'optimise'")
    p.add_argument("--thumb-pip", default="thumb_mcp", choices=["thumb_cmc", "thumb_mcp", "thumb_ip"],
                   help="human thumb keypoint that plays the PIP role in rules B and C")
    p.add_argument("--kernel", default="norm", choices=["norm", "squared", "huber"])
    p.add_argument("--solver", default="lm", choices=["lm", "ipopt"])
    p.add_argument("--smoothness", type=number(0.0, 1e4), default=0.0,
                   help="temporal smoothness weight (sequences), 0..1e4")
    p.add_argument("--self-collision", action="store_true", help="penalise finger-finger collisions")
    p.add_argument("--object", help="object mesh (its convex hull is kept out of the hand)")
    p.add_argument("--object-units", default="m", choices=["m", "cm", "mm"], help="length unit of the object mesh")
    p.add_argument("--no-contact-targets", action="store_true",
                   help="with --object: aim at the captured targets even where they are inside the object")
    p.add_argument("--object-pose", help="object pose file [.npy/.npz[:KEY]/.txt/.csv]: (4,4), (3,4) or per frame")
    p.add_argument("--key", default="keypoints", help="array name inside an .npz keypoints file")
    p.add_argument("--order", default="mediapipe", help="keypoint order of the file (mediapipe, openpose, mano)")
    p.add_argument("--units", default="m", choices=["m", "cm", "mm"], help="length unit of the keypoints file")
    p.add_argument("--input-side", default="right", choices=["right", "left"], help="side of the human hand")
    p.add_argument("--missing", default="raise", choices=["raise", "keep"],
                   help="occluded (NaN) keypoints: refuse the file (default) or skip those frames")
    p.add_argument("--outliers", default="raise", choices=["raise", "drop"],
                   help="outlier keypoints (far beyond a hand's size): refuse (default) or skip those frames")
    p.add_argument("--frames", type=frames_arg, help="frame range START:STOP of the sequence to map")
    p.add_argument("--out", help="write the result to this .npz (exactly this path)")
    p.add_argument("--chunk", type=number(1, 10**6, integer=True), default=CHUNK_FRAMES,
                   help=f"frames mapped per chunk (bounded memory; default {CHUNK_FRAMES})")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.add_argument("--refine", action="store_true", help="then `retarget refine` the mapped poses (needs --object)")
    add_refine_options(p)


class _Summary:
    """SequenceResult.summary() over a sequence mapped chunk by chunk: running sums, per-frame scalars only."""

    def __init__(self):
        self.n = 0
        self.converged = 0
        self.err_sum, self.err_count, self.err_max = 0.0, 0, -np.inf
        self.seconds: list[np.ndarray] = []  # 8 bytes per frame: the median needs them all
        self.failed: list[int] = []
        self.reasons: dict[str, int] = {}
        self.converged_mean_only = 0
        self.sums: dict[str, list[float]] = {}
        self.first: dict | None = None
        self.overhead = 0.0

    def _mean(self, name: str, values: np.ndarray) -> None:
        s = self.sums.setdefault(name, [0.0, 0])
        s[0] += float(np.sum(values))
        s[1] += int(np.size(values))

    def add(self, seq) -> None:
        from retarget.mapping.result import STATUS_NAMES  # deferred: casadi, scipy

        if self.first is None:
            self.first = seq.summary()
        err = seq.keypoint_error
        ok = np.isfinite(err).all(axis=1)
        if ok.any():
            self.err_sum += float(np.sum(err[ok]))
            self.err_count += int(err[ok].size)
            self.err_max = max(self.err_max, float(np.max(err[ok])))
        self.converged += int(np.sum(seq.converged))
        self.seconds.append(np.asarray(seq.seconds, float))
        self.failed += [self.n + int(i) for i in np.flatnonzero(~seq.converged)]  # every one: no cut
        for st, n in zip(*np.unique(seq.status[~seq.converged], return_counts=True)):
            self.reasons[STATUS_NAMES[st]] = self.reasons.get(STATUS_NAMES[st], 0) + int(n)
        if seq.converged_mean_only is not None:
            self.converged_mean_only += int(np.sum(seq.converged_mean_only))
        if seq.max_penetration is not None:
            pen = seq.max_penetration[np.isfinite(seq.max_penetration)]
            self._mean("mean_max_penetration_mm", np.maximum(pen, 0) * 1e3)
        if seq.self_collision is not None:
            self._mean("self_collision_rate", np.asarray(seq.self_collision, float))
        if seq.target_shift is not None:
            self._mean("mean_target_shift_mm", seq.target_shift[ok] * 1e3)
            self._mean("mean_capture_error_mm", seq.capture_error[ok] * 1e3)
        self.overhead += float(seq.info.get("python_overhead_ms_per_frame", 0.0)) * len(seq)
        self.n += len(seq)

    def result(self) -> dict:
        out = dict(self.first)
        seconds = np.concatenate(self.seconds) if self.seconds else np.zeros(0)
        out.update(
            frames=self.n, converged_fraction=self.converged / self.n if self.n else 0.0,
            mean_keypoint_error_mm=self.err_sum / self.err_count * 1e3 if self.err_count else None,
            max_keypoint_error_mm=self.err_max * 1e3 if self.err_count else None,
            ms_per_frame=float(np.median(seconds) * 1e3) if seconds.size else None,
            converged_frames=self.converged, failed_frames=self.failed, failure_reasons=self.reasons,
        )
        if "converged_fraction_mean_only" in out:
            out["converged_fraction_mean_only"] = self.converged_mean_only / self.n if self.n else 0.0
        for name, (total, count) in self.sums.items():
            out[name] = total / count if count else None
        if "python_overhead_ms_per_frame" in out and self.n:
            out["python_overhead_ms_per_frame"] = self.overhead / self.n
        return out


def _scale_sample(kp, frames: range, T_world_object):
    """Keypoints (and per-frame poses) the scale is resolved on: the whole selection up to SCALE_SAMPLE frames,
    else every k-th frame (the 'auto' scale is a median over frames; 'optimise' uses <= 20 frames anyway)."""
    stride = max(1, -(-len(frames) // SCALE_SAMPLE))
    step = stride * 1024
    # copies of the strided views: a view would keep its whole block alive
    k = np.concatenate([kp.frames(frames.start + i, min(frames.start + i + step, frames.stop))[::stride].copy()
                        for i in range(0, len(frames), step)])
    T_wo = T_world_object if T_world_object is None or T_world_object.ndim == 2 else T_world_object[::stride]
    return k, T_wo


def run(args: argparse.Namespace) -> int:
    from hands.human.keypoints_io import open_keypoints  # deferred: scipy
    from hands.robot import load_hand  # deferred: pinocchio, scipy
    from retarget.joint_mapping import map_linear_cli  # deferred: scipy
    from retarget.mapping import (  # deferred: casadi, scipy, trimesh
        ContactOptions,
        KeypointCost,
        MappingOptions,
        ProblemOptions,
        Retargeter,
        SolverOptions,
    )
    from retarget.mapping.problem import ConvexParts  # deferred: casadi
    from retarget.mapping.result import NPZ_CONSTANTS  # deferred: casadi, scipy
    from transfer.objects import load_object  # deferred: trimesh

    out = out_path(args.out, (".npz",), inputs=[args.keypoints, args.object, pose_file(args.object_pose)])
    if args.object and not args.object_pose:
        raise RetargetError("--object needs --object-pose (the object's pose in the keypoints' frame)")
    # validated as a whole, read chunk by chunk (a .npy / np.savez input is memory-mapped)
    kp = open_keypoints(args.keypoints, order=args.order, key=args.key, side=args.input_side, units=args.units,
                        missing=args.missing, outliers=args.outliers)
    frames = select_frames(len(kp), args.frames, args.keypoints)
    T = len(frames)
    hand = load_hand(args.hand, side=args.side, description=args.description)
    if hand.description is None:
        raise RetargetError(f"--hand {args.hand} is a model without a hand description (which robot frame plays "
                            "which human keypoint): pass --description HAND.toml (README, 'Adding a new hand')")
    T_world_object, parts = None, None
    if args.object:
        obj = load_object(args.object, units=args.object_units)  # the mesh's own checks (units, faces)
        parts = ConvexParts.from_object(obj)  # the real shape: its convex decomposition, in metres
        if not args.object_pose:
            raise RetargetError("--object needs --object-pose (the object's pose in the keypoints' frame)")
    if args.object_pose:
        T_world_object = read_pose_arg(args.object_pose)
        if len(T_world_object) == 1:
            T_world_object = T_world_object[0]
        else:
            T_world_object = T_world_object[args.frames or slice(None)]  # the same selection as the keypoints
            if len(T_world_object) != T:
                raise RetargetError(
                    f"--object-pose has {len(T_world_object)} poses for {T} keypoint frames; "
                    "give one pose or one per frame (use --frames to select matching ranges)"
                )
    if args.method == "linear":
        def mapper(k, _T_wo):
            return map_linear_cli(hand, k, args)

        chunk = T  # the linear map resolves its scale per call: one call keeps one scale
    else:
        options = MappingOptions(solver=args.solver, solver_options=SolverOptions(smoothness=args.smoothness),
                                 problem=ProblemOptions(keypoint_cost=KeypointCost(kernel=args.kernel)),
                                 thumb_pip=args.thumb_pip)
        contact = ContactOptions(contact_targets=not args.no_contact_targets, self_collision=args.self_collision)
        rt = Retargeter(hand, args.rule, wrist=args.wrist, scale=args.scale, object_parts=parts, contact=contact,
                        options=options)
        # one scale for the whole sequence (as unchunked), then chunk after chunk at that scale
        scale = rt.resolve_scale(*_scale_sample(kp, frames, T_world_object))

        def mapper(k, T_wo):
            return rt.map_sequence(k, T_wo, scale=scale, input_mirror=kp.mirror if kp.side == "left" else None)

        chunk = args.chunk
    if args.refine:  # refinement takes the whole (short) selection: mapped in one go, then refined

        if not args.object:
            raise RetargetError("--refine needs --object and --object-pose")
        keypoints = kp.frames(frames.start, frames.stop)
        seq = mapper(keypoints, T_world_object)
        res = refine.refine_from_args(hand, seq, args.object, T_world_object, args, keypoints=keypoints)
        if out:
            res.save_npz(out)
        refine.print_summary(res, args.json)
        return 0
    summary = _Summary()
    writer = NpzStream(out) if out else contextlib.nullcontext()
    bar = progress(T, f"map {hand.name}", quiet=args.quiet)
    try:
        with writer, bar:
            for a in range(0, T, chunk):
                b = min(a + chunk, T)
                T_wo = T_world_object if T_world_object is None or T_world_object.ndim == 2 else T_world_object[a:b]
                seq = mapper(kp.frames(frames.start + a, frames.start + b), T_wo)
                summary.add(seq)
                if out:
                    arrays = seq.npz_arrays()
                    writer.append(**{k: v for k, v in arrays.items() if k not in NPZ_CONSTANTS})
                    if a == 0:
                        writer.put(**{k: arrays[k] for k in NPZ_CONSTANTS if k in arrays})
                bar.update(b - a)
    except KeyboardInterrupt:
        kept = f"{out} was not written (a previous file there is unchanged)" if out else "nothing was written"
        raise CommandInterrupted(f"after {summary.n} of {T} frames; {kept}") from None
    result = summary.result()
    if kp.outliers.any():
        bad = np.flatnonzero(kp.outliers[frames.start:frames.stop].any(axis=1))
        result["input_outlier_frames"] = [int(i) for i in bad[:50]]
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>28}: {v}")
    if result["converged_fraction"] < 1.0:
        print(f"retarget map: {len(result['failed_frames'])} of {result['frames']} frame(s) did not converge "
              f"({', '.join(f'{n} {r}' for r, n in result['failure_reasons'].items())}; see failed_frames)",
              file=sys.stderr)
    return 0
