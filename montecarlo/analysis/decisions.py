"""Decisions from a run's cells: the cheapest combination meeting the yield target, the
Pareto set of cost and yield, the cost per conforming drive and the one-off quote.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..mc.study import Study


def pareto(cells: Sequence[dict]) -> list[dict]:
    """Cells no other cell beats on both cost (lower) and yield lower bound (higher)."""
    front = []
    for c in cells:
        dominated = any(
            o["cost"] <= c["cost"]
            and o["yield_ci_low"] >= c["yield_ci_low"]
            and (o["cost"] < c["cost"] or o["yield_ci_low"] > c["yield_ci_low"])
            for o in cells
        )
        if not dominated:
            front.append(c)
    return sorted(front, key=lambda c: (c["cost"], c["yield_ci_low"]))


def cost_per_conforming(cell: dict) -> float:
    """Expected cost per conforming unit, ``cost / yield`` (inf when nothing conforms)."""
    return cell["cost"] / cell["yield"] if cell["yield"] > 0 else math.inf


def units_to_make(probability: float, quantile: float) -> float:
    """Units to make until one conforms, at ``quantile`` (geometric distribution)."""
    if probability >= 1.0:
        return 1.0
    if probability <= 0.0:
        return math.inf
    return float(math.ceil(math.log1p(-quantile) / math.log1p(-probability) - 1e-12))


def one_off_quote(cell: dict, risk: float = 0.9) -> dict:
    """The one-off view of a combination: conformance, units to make, quoted cost.

    The quote covers the ``risk`` quantile of the number of units made until one
    conforms, taken at the lower confidence bound of the yield (so it is on the safe side
    of the sampling error too).
    """
    p, p_low = cell["yield"], cell["yield_ci_low"]
    units = units_to_make(p_low, risk)
    return {
        "profile_grade": cell["profile_grade"],
        "bore_grade": cell["bore_grade"],
        "probability_conforming": p,
        "probability_conforming_low": p_low,
        "expected_units": (1.0 / p) if p > 0 else math.inf,
        "risk_quantile": risk,
        "units_at_risk": units,
        "unit_cost": cell["cost"],
        "quoted_cost": cell["cost"] * units,
    }


def recommend(study: Study, cells: list[dict]) -> tuple[dict | None, str | None]:
    """The cheapest combination whose lower confidence bound on yield reaches the target.

    Ties in cost go to the higher lower bound, then to the coarser grades.
    """
    feasible = [c for c in cells if c["yield_ci_low"] >= study.limits.target_yield]
    if not feasible:
        best = max(cells, key=lambda c: c["yield_ci_low"])
        reason = (
            f"no combination reaches a yield of {study.limits.target_yield:.1%} at {study.limits.confidence:.0%} "
            f"confidence; the best is IT{best['profile_grade']}/IT{best['bore_grade']} with a lower bound of "
            f"{best['yield_ci_low']:.1%}"
        )
        open_ = [c for c in cells if not c.get("decided", True) and c.get("samples_to_decide")]
        if open_:  # more samples would decide: say how many
            c = min(open_, key=lambda c: (c["cost"], -c["yield"]))
            reason += (
                f"; IT{c['profile_grade']}/IT{c['bore_grade']} is undecided (yield {c['yield']:.1%}, interval "
                f"{c['yield_ci_low']:.1%}–{c['yield_ci_high']:.1%}): about {c['samples_to_decide']:,} samples per "
                "combination would decide it (--samples)"
            )
        return None, reason
    chosen = min(feasible, key=lambda c: (c["cost"], -c["yield_ci_low"], -c["profile_grade"], -c["bore_grade"]))
    return {
        k: chosen[k] for k in ("profile_grade", "bore_grade", "cost", "yield", "yield_ci_low", "yield_ci_high")
    }, None


def borderline(study: Study, cells: list[dict], chosen: dict | None) -> list[dict]:
    """The combinations cheaper than the recommendation (every one, without it) whose
    yield interval straddles the target: more samples could make one of them the answer.
    Cheapest first, each with about how many samples would decide it."""
    cost = chosen["cost"] if chosen else math.inf
    open_ = [c for c in cells if not c.get("decided", True) and c["cost"] < cost]
    return [
        {k: c.get(k) for k in ("profile_grade", "bore_grade", "cost", "yield", "yield_ci_low", "yield_ci_high",
                               "samples", "samples_to_decide")}
        for c in sorted(open_, key=lambda c: (c["cost"], -c["yield"]))
    ]  # fmt: skip
