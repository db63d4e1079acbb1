"""A run's analysis for ``summary.json``: everything the report shows beyond the yields
(surfaces, allowable tolerances, views, contributions, the quote, the paper's tables).
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from ..errors import AnalysisError
from ..model.kinematics import max_profile_error
from ..model.tolerances import profile_zone
from ..paper.reproduce import paper_surface, reproduction_rows
from .allowable import allowable_bore, allowable_profile, bore_zone_or_none, profile_zone_or_none
from .contributions import contributions
from .decisions import cost_per_conforming, one_off_quote, pareto
from .surfaces import (
    fit_backlash_surface,
    fit_fluctuation_model,
    fit_lost_motion_surface,
    fit_yield_model,
    fluctuation_grid,
    uniform_grid,
)
from .views import stack_views


def _grade_span(grades: Sequence[int], zone) -> list[float]:
    """Zones of the study's grades widened by one grade each side (at least three sizes)."""
    span = range(max(1, min(grades) - 1), min(18, max(grades) + 1) + 1)
    return sorted({z for g in span if (z := zone(g)) is not None})


def analyse_run(study, cells: list[dict], samples: pd.DataFrame, chosen: dict | None) -> dict:
    """Everything :mod:`montecarlo.report.html` shows beyond the cells, for ``summary.json``.

    The uniform grid, its fitted surfaces and the allowable tolerances come from the exact
    solver; the Pareto set, the quote, the yield model and the contributions from the
    Monte Carlo cells and samples.
    """
    drive = study.drive
    out: dict = {}
    for cell in cells:
        cell["cost_per_conforming"] = cost_per_conforming(cell)
    front = pareto(cells)
    out["pareto"] = [[c["profile_grade"], c["bore_grade"]] for c in front]
    focus = chosen or max(cells, key=lambda c: c["yield_ci_low"])
    cell = next(
        c for c in cells if (c["profile_grade"], c["bore_grade"]) == (focus["profile_grade"], focus["bore_grade"])
    )
    out["one_off_quote"] = one_off_quote(cell)
    out["stack_views"] = stack_views(study, cell["profile_grade"], cell["bore_grade"], cell)
    out["yield_model"] = fit_yield_model(cells, study).as_dict()
    out["contributions"] = {
        name: contributions(samples, name) for name in ("fluctuation_percent", "lost_motion_arcmin") if name in samples
    }

    # The uniform worst case of each grade: every lobe at its zone's far end, every ring pin at its thinnest.
    thinnest = study.ring_pin_range[1]
    profile_sizes = [
        study.profile_modification - (z / 2 if study.profile_centred else 0.0) + z + thinnest
        for z in _grade_span(study.profile_grades, lambda g: profile_zone_or_none(drive, g))
    ]
    profile_sizes = [d for d in profile_sizes if d < max_profile_error(drive)]
    surfaces: dict = {}
    allowable: dict = {}
    if drive.output is not None:
        bore_sizes = _grade_span(study.bore_grades, lambda g: bore_zone_or_none(drive, g))
        grid = uniform_grid(drive, profile_sizes, bore_sizes)
        surfaces["grid"] = grid.to_dict(orient="records")
        surfaces["dphi"] = fit_backlash_surface(grid).as_dict()
        surfaces["lost_motion"] = fit_lost_motion_surface(grid).as_dict()
        surfaces["paper"] = paper_surface(drive)
        if study.limits.lost_motion_arcmin is not None:
            d = study.profile_floor(cell["profile_grade"]) + profile_zone(drive, cell["profile_grade"]) + thinnest
            try:
                answer = allowable_bore(drive, d, lost_motion_arcmin=study.limits.lost_motion_arcmin, grid=grid)
                allowable["bore"] = {**answer.as_dict(), "profile_grade": cell["profile_grade"]}
            except AnalysisError as error:
                allowable["bore"] = {"error": str(error), "profile_grade": cell["profile_grade"]}
    else:
        grid = uniform_grid(drive, profile_sizes, [])
        surfaces["grid"] = grid.to_dict(orient="records")
    answer = allowable_profile(drive, study.limits.fluctuation_percent)
    allowable["profile"] = answer.as_dict()
    out["surfaces"] = surfaces
    out["allowable"] = allowable
    out["focus"] = [cell["profile_grade"], cell["bore_grade"]]
    if paper_surface(drive) is not None:  # the seed's drive: compare with its tables
        out["reproduction"] = reproduction_rows()
        out["fluctuation_model"] = fit_fluctuation_model(fluctuation_grid()).as_dict()
    return out
