"""Build an annotation dataset: human grasps × hands × rules through the grasp pipeline, as Parquet shards.

The work is cut into shards (``shard_size`` grasps of one hand and rule). A worker maps, validates and writes its
shard to ``OUT/shards/<task>.parquet`` atomically (a temporary file, then ``os.replace``), so a shard file is
either complete or absent; the driver appends a line to ``OUT/done.log`` per finished shard. ``OUT/plan.json``
fixes the inputs: a rerun with the same inputs skips every shard on disk and builds the rest (an interrupted
build — SIGINT, a killed worker, a crash — resumes with nothing lost or duplicated); other inputs are refused.
Results never pass through the driver, so its memory does not grow with the number of annotations.

Engines: "local" (a process pool, spawn) and "ray" (the same shard function as a Ray task; ``ray.init()`` to
the cluster in RAY_ADDRESS, or a local instance; a killed Ray worker's task is retried).
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from hands.fileio import write_json

from ..errors import RetargetError
from ..study.grasps import GraspInput, load_grasps
from ..study.pipeline import GraspPipeline, PipelineOptions, check_setup
from .schema import SCHEMA_VERSION, annotation_row, arrow_schema
from .split import split_objects

ENGINES = ("local", "ray")


class DatasetError(RetargetError):
    """A dataset build or read that cannot go on (names the folder or file and what to do)."""


@dataclass(frozen=True)
class ShardTask:
    """One shard of a build, a worker's job: up to ``shard_size`` grasps of one (hand, rule) pair, written under
    ``id``; ``split`` maps each object to "train" or "test"."""

    id: str
    hand: str
    rule: str
    grasps: tuple[GraspInput, ...]
    split: dict = field(default_factory=dict)  # object -> "train" | "test"


@dataclass(frozen=True)
class BuildReport:
    out: str
    tasks: int
    skipped: int  # already on disk when the build started
    built: int
    annotations: int  # rows on disk after the build
    failed: int  # rows with status "failed"
    seconds: float
    interrupted: bool = False

    @property
    def complete(self) -> bool:
        return self.skipped + self.built == self.tasks

    def to_dict(self) -> dict:
        return {**asdict(self), "complete": self.complete}


_PIPELINES: dict = {}


def _pipeline(hand_name: str, options: PipelineOptions):
    key = (hand_name, options)
    if key not in _PIPELINES:
        from hands.robot import load_hand  # deferred: pinocchio, scipy

        _PIPELINES[key] = GraspPipeline(load_hand(hand_name), options)
    return _PIPELINES[key]


def build_shard(out_dir: str, task: ShardTask, options: PipelineOptions) -> tuple[str, int, int, float]:
    """Run one shard and write it atomically; returns (task id, rows, failed rows, seconds). Runs in a worker."""
    import pyarrow as pa  # deferred: pyarrow
    import pyarrow.parquet as pq  # deferred: pyarrow

    t0 = time.perf_counter()
    rows = []
    try:
        pipe = _pipeline(task.hand, options)
        names = pipe.hand.joint_names
        for g in task.grasps:
            rows.append(annotation_row(pipe.run(g, task.rule), g, names, task.split.get(g.object_name, "train")))
    except Exception as exc:  # the hand itself cannot be loaded: every grasp of the shard is a failed row
        rows = [{**{k: None for k in arrow_schema().names}, "annotation_id": f"{task.hand}/{task.rule}/{g.id}",
                 "grasp": g.id, "hand": task.hand, "rule": task.rule, "object": g.object_name,
                 "category": g.category, "intent": g.intent, "split": task.split.get(g.object_name, "train"),
                 "status": "failed", "reason": f"hand: {type(exc).__name__}: {exc}", "joint_names": [], "q": [],
                 "actuators": [], "converged": False, "passed": False} for g in task.grasps]
    table = pa.Table.from_pylist(rows, schema=arrow_schema())
    shards = Path(out_dir) / "shards"
    tmp = shards / f".{task.id}.{os.getpid()}.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, shards / f"{task.id}.parquet")  # atomic: the shard is whole or absent
    failed = sum(r["status"] != "ok" for r in rows)
    return task.id, len(rows), failed, time.perf_counter() - t0


def plan_tasks(grasps: list[GraspInput], hands, rules, shard_size: int) -> list[ShardTask]:
    split = split_objects([g.object_name for g in grasps])
    tasks = []
    for h in hands:
        for r in rules:
            for k in range(0, len(grasps), shard_size):
                tasks.append(ShardTask(f"{h}-{r}-{k // shard_size:05d}", h, r, tuple(grasps[k:k + shard_size]),
                                       split))
    return tasks


def _plan_record(manifest: Path, hands, rules, options: PipelineOptions, shard_size: int, n_tasks: int,
                 split: dict) -> dict:
    return {"schema_version": SCHEMA_VERSION, "manifest": str(manifest.resolve()),
            "manifest_sha1": hashlib.sha1(manifest.read_bytes()).hexdigest(), "hands": list(hands),
            "rules": list(rules), "options": {k: v for k, v in asdict(options).items()}, "shard_size": shard_size,
            "tasks": n_tasks, "split": split}


def _check_plan(out: Path, plan: dict) -> None:
    path = out / "plan.json"
    if path.exists():
        old = json.loads(path.read_text())
        diff = [k for k in plan if k != "manifest" and old.get(k) != plan[k]]
        if diff:
            raise DatasetError(f"{out} holds a build with other inputs ({', '.join(diff)} differ): resume it with "
                               f"its own inputs, or give a new --out")
    else:
        out.mkdir(parents=True, exist_ok=True)
        write_json(path, plan, indent=1)
    (out / "shards").mkdir(exist_ok=True)


def shards_on_disk(out: Path) -> set[str]:
    return {p.stem for p in (Path(out) / "shards").glob("*.parquet")}


def _log(out: Path, task_id: str, rows: int, failed: int, seconds: float) -> None:
    with open(out / "done.log", "a") as f:
        f.write(json.dumps({"task": task_id, "rows": rows, "failed": failed, "seconds": round(seconds, 3)}) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _ignore_sigint() -> None:
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver handles Ctrl-C and lets running shards finish


def _run_local(out, todo, options, workers, on_done, max_restarts: int = 3) -> None:
    import multiprocessing as mp  # deferred: multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed  # deferred: concurrent
    from concurrent.futures.process import BrokenProcessPool  # deferred: concurrent

    pending = list(todo)
    restarts = 0
    while pending:
        pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_ignore_sigint)
        try:
            futs = {pool.submit(build_shard, str(out), t, options): t for t in pending}
            for fut in as_completed(futs):
                on_done(*fut.result())
                pending.remove(futs[fut])
        except BrokenProcessPool:
            # a worker died (killed, out of memory): redo the shards not on disk. Those on disk whose result the
            # broken pool never returned (the other workers' last ones) are reported from their files.
            restarts += 1
            done = shards_on_disk(out)
            for t in pending:
                if t.id in done:
                    on_done(t.id, *shard_rows(out / "shards" / f"{t.id}.parquet"), 0.0)
            pending = [t for t in pending if t.id not in done]
            if restarts > max_restarts:
                raise DatasetError(f"worker processes died {restarts} times; {len(pending)} shards left: rerun "
                                   "the same command to resume") from None
            print(f"retarget dataset: a worker died; restarting the pool for {len(pending)} shards",
                  file=sys.stderr)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _run_ray(out, todo, options, workers, on_done) -> None:
    try:
        import ray  # deferred: ray
    except ImportError:
        raise DatasetError("--engine ray needs Ray: pip install 'retarget[ray]' (or use --engine local)") from None
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        kw = {} if address else {"num_cpus": workers, "include_dashboard": False}
        ray.init(address=address, log_to_driver=False, runtime_env={"env_vars": {"MUJOCO_GL": "osmesa"}}, **kw)
    remote = ray.remote(num_cpus=1, max_retries=3)(build_shard)
    refs = {remote.remote(str(out), t, options): t for t in todo}
    try:
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            for r in ready:
                refs.pop(r)
                on_done(*ray.get(r))
    finally:
        for r in refs:
            ray.cancel(r)


def build_dataset(manifest, hands, out, *, rules=("C",), engine: str = "local", workers: int = 2,
                  options: PipelineOptions = PipelineOptions(), shard_size: int = 16,
                  progress: bool = True) -> BuildReport:
    """Build (or resume) the dataset of ``manifest``'s grasps on ``hands`` × ``rules`` in folder ``out``."""
    from tqdm import tqdm  # deferred: tqdm

    if engine not in ENGINES:
        raise DatasetError(f"unknown engine {engine!r}; valid engines: {', '.join(ENGINES)}")
    if workers < 1 or shard_size < 1:
        raise DatasetError(f"workers and shard_size must be >= 1, got {workers} and {shard_size}")
    if not hands or not rules:
        raise DatasetError("give at least one hand and one rule")
    check_setup(hands, rules)  # one clear error for a bad hand or rule before any worker starts
    t0 = time.perf_counter()
    manifest, out = Path(manifest), Path(out)
    grasps = load_grasps(manifest)
    tasks = plan_tasks(grasps, hands, rules, shard_size)
    _check_plan(out, _plan_record(manifest, hands, rules, options, shard_size, len(tasks), tasks[0].split))
    for tmp in (out / "shards").glob(".*.tmp"):  # a shard a killed worker did not finish
        tmp.unlink()
    done = shards_on_disk(out)
    logged = _logged(out)
    for t in done - logged:  # finished after the driver stopped listening (interrupt): record them now
        _log(out, t, -1, -1, 0.0)
    todo = [t for t in tasks if t.id not in done]
    state = {"built": 0}
    bar = tqdm(total=sum(len(t.grasps) for t in tasks), initial=sum(len(t.grasps) for t in tasks if t.id in done),
               desc="dataset", unit="annotation", disable=not progress)

    def on_done(task_id, rows, failed, seconds):
        _log(out, task_id, rows, failed, seconds)
        state["built"] += 1
        bar.update(rows)

    interrupted = False
    try:
        if todo:
            (_run_local if engine == "local" else _run_ray)(out, todo, options, workers, on_done)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    report = BuildReport(str(out), len(tasks), len(done), state["built"], *count_rows(out),
                         time.perf_counter() - t0, interrupted)
    if report.complete:
        write_json(out / "dataset.json", {**report.to_dict(), **info(out)}, indent=1, default=str)
    return report


def _logged(out: Path) -> set[str]:
    path = out / "done.log"
    if not path.exists():
        return set()
    return {json.loads(line)["task"] for line in path.read_text().splitlines() if line.strip()}


def count_rows(out) -> tuple[int, int]:
    """(rows, failed rows) of the shards on disk (reads only the status column)."""
    n = failed = 0
    for p in sorted((Path(out) / "shards").glob("*.parquet")):
        rows, bad = shard_rows(p)
        n, failed = n + rows, failed + bad
    return n, failed


def shard_rows(path: Path) -> tuple[int, int]:
    """(rows, failed rows) of one shard file (reads only the status column)."""
    import pyarrow.compute as pc  # deferred: pyarrow
    import pyarrow.parquet as pq  # deferred: pyarrow

    col = pq.read_table(path, columns=["status"])["status"]
    return len(col), int(pc.sum(pc.not_equal(col, "ok")).as_py() or 0)


def info(out) -> dict:
    """Counts of a dataset folder: annotations, ok/failed, per hand, rule, split, object, category."""
    import pyarrow.dataset as ds  # deferred: pyarrow

    out = Path(out)
    if not (out / "plan.json").exists():
        raise DatasetError(f"{out} is not a dataset folder (no plan.json): build one with `retarget dataset build`")
    plan = json.loads((out / "plan.json").read_text())
    cols = ("hand", "rule", "split", "object", "category", "status")
    counts: dict = {c: {} for c in cols}
    n = passed = 0
    data = ds.dataset(str(out / "shards"), format="parquet", schema=arrow_schema())
    for batch in data.to_batches(columns=[*cols, "passed"]):  # streamed: memory independent of the size
        n += batch.num_rows
        passed += sum(bool(v) for v in batch.column("passed").to_pylist())
        for c in cols:
            for d in batch.column(c).value_counts().to_pylist():
                counts[c][d["values"]] = counts[c].get(d["values"], 0) + d["counts"]
    shards = len(shards_on_disk(out))
    return {"annotations": n, "shards": shards, "tasks": plan["tasks"], "complete": shards == plan["tasks"],
            "passed": passed,
            **{f"by_{k}": v for k, v in counts.items()}, "hands": plan["hands"], "rules": plan["rules"],
            "split_objects": plan["split"]}


def read_annotations(out, columns=None, filter_expr=None):
    """The annotations of a dataset folder as a pyarrow Table (sorted by annotation_id)."""
    import pyarrow.dataset as ds  # deferred: pyarrow

    out = Path(out)
    if not (out / "shards").is_dir():
        raise DatasetError(f"{out} is not a dataset folder (no shards/): build one with `retarget dataset build`")
    t = ds.dataset(str(out / "shards"), format="parquet", schema=arrow_schema()).to_table(columns=columns,
                                                                                         filter=filter_expr)
    return t.sort_by("annotation_id") if "annotation_id" in t.column_names else t
