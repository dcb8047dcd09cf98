"""Figures the benchmarks' refinement tables share (bench_refinement, bench_transfer)."""
from __future__ import annotations

import numpy as np


def held_figures(rows: list[dict]) -> tuple[list[dict], int, int, object, float]:
    """Of per-grasp refinement records (``RefinedGrasp.to_dict`` keys): (the held ones, how many of them a re-seat
    held, how many of them have a settled force-closure margin > 0, the max penetration mm of all ("-": none
    measured), their mean fingertip displacement mm (NaN: none))."""
    held = [x for x in rows if x["status"] == "held"]
    pen = [x["max_penetration_mm"] for x in rows if x["max_penetration_mm"] is not None]
    tips = [x["tip_displacement_mm"] for x in rows if x["tip_displacement_mm"] is not None]
    return (held, sum(x["strategy"] != "refined" for x in held), sum((x["settled_fc_margin"] or 0) > 0 for x in held),
            max(pen) if pen else "-", float(np.mean(tips)) if tips else float("nan"))
