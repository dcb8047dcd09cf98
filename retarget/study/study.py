"""The mapping-rule study: hands × rules × grasps through :class:`GraspPipeline`, one table row per hand and rule.

Per hand and rule over its grasps: the paper's average maximum penetration (mm, into the tool's convex hull) and
convergence rate, plus the mean keypoint error, force-closure rate and mean margin, the validation's maximum
penetration into the mesh, the MuJoCo pass rate and the failures. Outputs: ``grasps.csv`` (one row per grasp),
``table.csv`` and ``table.md`` (the aggregate), ``study.png`` (bars per hand and rule), ``study.json``.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hands.fileio import atomic_write, write_json, write_text

from .grasps import GraspInput
from .pipeline import GraspPipeline, PipelineOptions, check_setup

# the paper's table (drill, rule study): rule -> (average maximum penetration mm, convergence rate)
PAPER_REFERENCE = {"A": (29.2, 0.0), "B": (4.2, 1.0), "C": (3.1, 1.0)}

TABLE_COLUMNS = ("hand", "rule", "grasps", "convergence_rate", "avg_max_hull_penetration_mm", "keypoint_error_mm",
                 "force_closure_rate", "fc_margin", "max_penetration_mm", "mujoco_pass_rate", "passed_rate",
                 "failed")
GRASP_COLUMNS = ("grasp", "hand", "rule", "object", "category", "intent", "status", "reason", "converged",
                 "keypoint_error_mm", "capture_error_mm", "hull_penetration_mm", "force_closure", "fc_margin",
                 "n_contacts", "max_penetration_mm", "penetration_volume_cm3", "self_collision", "mujoco_passed",
                 "passed", "seconds")


def _mean(values) -> float:
    v = np.array([x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))], float)
    return float(v.mean()) if v.size else float("nan")


def aggregate(rows: list[dict]) -> list[dict]:
    """One summary per (hand, rule), in first-seen order. Rates are over the grasps where the check ran."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["hand"], r["rule"]), []).append(r)
    out = []
    for (hand, rule), rs in groups.items():
        out.append({
            "hand": hand, "rule": rule, "grasps": len(rs),
            "convergence_rate": _mean([float(r["converged"]) for r in rs]),
            "avg_max_hull_penetration_mm": _mean([r["hull_penetration_mm"] for r in rs]),
            "keypoint_error_mm": _mean([r["keypoint_error_mm"] for r in rs]),
            "force_closure_rate": _mean([None if r["force_closure"] is None else float(r["force_closure"])
                                         for r in rs]),
            "fc_margin": _mean([r["fc_margin"] for r in rs]),
            "max_penetration_mm": _mean([r["max_penetration_mm"] for r in rs]),
            "mujoco_pass_rate": _mean([None if r["mujoco_passed"] is None else float(r["mujoco_passed"])
                                       for r in rs]),
            "passed_rate": _mean([float(r["passed"]) for r in rs]),
            "failed": sum(r["status"] != "ok" for r in rs),
        })
    return out


@dataclass(frozen=True)
class StudyResult:
    rows: tuple[dict, ...]  # one per grasp, hand and rule (GraspPipeline.run)
    table: tuple[dict, ...]  # aggregate(rows)
    options: PipelineOptions

    def markdown(self) -> str:
        def fmt(v) -> str:
            if isinstance(v, float):
                return "n/a" if math.isnan(v) else f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"
            return str(v)

        lines = ["| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
        lines += ["| " + " | ".join(fmt(r[c]) for c in TABLE_COLUMNS) + " |" for r in self.table]
        ref = ", ".join(f"{k} {p:.1f} mm / {c:.0%}" for k, (p, c) in PAPER_REFERENCE.items())
        lines.append(f"\nPaper (drill, avg max penetration / convergence): {ref}")
        return "\n".join(lines)

    def write(self, out_dir, plot: bool = True) -> dict[str, Path]:
        """Write grasps.csv, table.csv, table.md, study.json (and study.png); returns name -> path."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"grasps": out / "grasps.csv", "table": out / "table.csv", "markdown": out / "table.md",
                 "json": out / "study.json"}
        _write_csv(paths["grasps"], self.rows, GRASP_COLUMNS)
        _write_csv(paths["table"], self.table, TABLE_COLUMNS)
        write_text(paths["markdown"], self.markdown() + "\n")
        write_json(paths["json"], {"options": self.options.__dict__, "table": list(self.table),
                                   "grasps": list(self.rows)}, indent=1, default=str)
        if plot:
            paths["plot"] = plot_study(self.table, out / "study.png")
        return paths


def _write_csv(path: Path, rows, columns) -> None:
    with atomic_write(path, "w", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def plot_study(table, path) -> Path:
    """Bars per hand and rule: avg max hull penetration, convergence, keypoint error, force closure / MuJoCo."""
    from matplotlib.figure import Figure  # deferred: matplotlib (no pyplot: leaves a notebook's backend alone)

    hands = list(dict.fromkeys(r["hand"] for r in table))
    rules = list(dict.fromkeys(r["rule"] for r in table))
    by = {(r["hand"], r["rule"]): r for r in table}
    panels = [("avg_max_hull_penetration_mm", "avg max penetration (mm)"), ("convergence_rate", "convergence rate"),
              ("keypoint_error_mm", "keypoint error (mm)"), ("force_closure_rate", "force-closure rate"),
              ("mujoco_pass_rate", "MuJoCo pass rate")]
    fig = Figure(figsize=(3.2 * len(panels), 3.2))
    axes = fig.subplots(1, len(panels))
    w = 0.8 / max(len(rules), 1)
    x = np.arange(len(hands))
    for ax, (key, title) in zip(axes, panels):
        for i, rule in enumerate(rules):
            vals = [by.get((h, rule), {}).get(key, float("nan")) for h in hands]
            ax.bar(x + (i - (len(rules) - 1) / 2) * w, np.nan_to_num(np.asarray(vals, float)), w, label=f"rule {rule}")
        if key == "avg_max_hull_penetration_mm":
            for i, rule in enumerate(rules):
                if rule in PAPER_REFERENCE:
                    ax.axhline(PAPER_REFERENCE[rule][0], ls=":", lw=1, color=f"C{i}")
        ax.set_xticks(x, hands, rotation=20)
        ax.set_title(title, fontsize=10)
    axes[0].legend(fontsize=8)
    fig.suptitle("mapping-rule study (dotted: the paper's drill numbers)", fontsize=10)
    fig.tight_layout()
    with atomic_write(path) as f:
        fig.savefig(f, dpi=110, format="png")
    return Path(path)


def run_study(hands, rules, grasps: list[GraspInput], options: PipelineOptions = PipelineOptions(), *,
              refine=None, progress: bool = True) -> StudyResult:
    """Every hand (Hand objects or names for ``load_hand``) × rule × grasp, with a tqdm bar (stderr)."""
    from tqdm import tqdm  # deferred: tqdm

    hands = check_setup(hands, rules)
    rows = []
    with tqdm(total=len(hands) * len(rules) * len(grasps), desc="study", unit="grasp", disable=not progress) as bar:
        for hand in hands:
            pipe = GraspPipeline(hand, options, refine=refine)
            for rule in rules:
                bar.set_postfix_str(f"{hand.name} rule {rule}")
                for g in grasps:
                    rows.append(pipe.run(g, rule))
                    bar.update()
    return StudyResult(tuple(rows), tuple(aggregate(rows)), options)
