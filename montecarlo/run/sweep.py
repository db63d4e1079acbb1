"""A study that sweeps features beside the profile and the bores (docs/model.md §6.8).

Each combination of the swept features' grades is a study of its own (:meth:`Study.at`),
run as any study is (its profile × bore grid in full, resumable, its own report); the
cheapest of all is the combination whose own recommendation, with the swept features'
costs added, costs least. Every combination draws the same random numbers (the streams are
keyed by the profile and bore grades alone), so their yields differ by the features' grades
only (common random numbers).

Up to :data:`FULL_SWEEP` combinations are all run. Beyond that the sweep is a coordinate
descent, not a grid: from the finest grade of every swept feature, each step runs the
combinations one feature coarser, moves to the cheapest of them that meets the target, and
stops when none is cheaper. It assumes that a coarser grade does not raise the yield (the
zones widen, the common random numbers keep the rest; the fluctuation need not grow with a
zone, docs/model.md §6.4), so it can stop at a local optimum; the sweep's record lists what
it ran.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..io.files import write_text
from ..mc.study import SWEPT, Study

FULL_SWEEP = 9  # combinations of the swept features run in full; beyond, a coordinate descent


@dataclass(frozen=True)
class Visit:
    """One combination of the swept features' grades, run: its summary and folder."""

    grades: dict[str, int]
    swept_cost: float  # the swept features' cost at these grades
    summary: dict
    folder: Path

    @property
    def total(self) -> float | None:
        """The combination's recommendation's cost with the swept features' added, or None."""
        chosen = self.summary.get("recommended")
        return None if not chosen else chosen["cost"] + self.swept_cost


def combinations(study: Study) -> list[dict[str, int]]:
    """Every combination of the swept features' grades, finest first."""
    names = [name for name, _ in study.sweep]
    return [dict(zip(names, grades, strict=True)) for grades in itertools.product(*(g for _, g in study.sweep))]


def sweep(study: Study, run: Callable[[Study], tuple[dict, Path]], say: Callable[[str], None]) -> dict:
    """Run the combinations of a sweeping study (all of them up to :data:`FULL_SWEEP`, else a
    coordinate descent) through ``run`` (a study to its summary and run folder), and choose.

    Returns the sweep's record: ``method``, ``visits`` (each combination's grades, its
    recommendation, costs and folder) and ``chosen`` (one of the visits, or None) with the
    ``reason`` where none meets the target."""
    every = combinations(study)
    seen: dict[tuple, Visit] = {}

    def visit(grades: dict[str, int]) -> Visit:
        key = tuple(grades.values())
        if key not in seen:
            label = ", ".join(f"{SWEPT[n][0]} IT{g}" for n, g in grades.items())
            say(f"{study.name}: sweep: {label} ({len(seen) + 1} of {len(every) if full else 'a descent'})")
            fixed = study.at(grades)
            summary, folder = run(fixed)
            seen[key] = Visit(grades, study.sweep_cost_of(grades), summary, folder)
        return seen[key]

    full = len(every) <= FULL_SWEEP
    if full:
        method = f"every combination of the swept features' grades ({len(every)})"
        for grades in every:
            visit(grades)
    else:
        method = (
            f"coordinate descent over {len(every):,} combinations of the swept features' grades: from the finest "
            "grade of each, a step runs the combinations one feature coarser and moves to the cheapest that meets "
            "the target, until none is cheaper (it assumes a coarser grade does not raise the yield, so it may stop "
            "at a local optimum)"
        )
        current = visit({name: grades[0] for name, grades in study.sweep})
        while current.total is not None:
            steps = []
            for name, grades in study.sweep:
                at = grades.index(current.grades[name])
                if at + 1 < len(grades):
                    steps.append(visit({**current.grades, name: grades[at + 1]}))
            better = [v for v in steps if v.total is not None and v.total < current.total]
            if not better:
                break
            current = _cheapest(better)
    feasible = [v for v in seen.values() if v.total is not None]
    chosen = _cheapest(feasible) if feasible else None
    return {
        "study": study.name,
        "title": study.title,
        "swept": {name: list(grades) for name, grades in study.sweep},
        "cost": {name: {str(g): c for g, c in costs.items()} for name, costs in study.sweep_cost.items()},
        "method": method,
        "combinations": len(every),
        "visits": [_visit_record(v) for v in seen.values()],
        "chosen": None if chosen is None else _visit_record(chosen),
        "reason": None if chosen else "no combination of the swept features' grades meets the target",
    }


def _cheapest(visits: list[Visit]) -> Visit:
    """The visit of least total cost; of equal ones, the coarser grades."""
    return min(visits, key=lambda v: (v.total, tuple(-g for g in v.grades.values())))


def _visit_record(v: Visit) -> dict:
    chosen = v.summary.get("recommended")
    keys = ("profile_grade", "bore_grade", "cost", "yield", "yield_ci_low", "yield_ci_high")
    return {
        "grades": dict(v.grades),
        "run": v.folder.name,
        "recommended": None if not chosen else {k: chosen[k] for k in keys},
        "swept_cost": v.swept_cost,
        "total_cost": v.total,
        "reason": v.summary.get("reason"),
    }


def write_sweep(out: Path, record: dict) -> Path:
    """``out/<study>-sweep.json``: the sweep's record beside its runs (its page is the
    report's, :func:`montecarlo.report.html.write_sweep_page`)."""
    path = out / f"{record['study']}-sweep.json"
    write_text(path, json.dumps(record, indent=2) + "\n")
    return path
