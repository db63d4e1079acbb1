"""Which tolerance to pay for: where the spread of each figure comes from.

- :func:`sobol_contributions`: inside one grade combination, the variance of each figure
  split over the features whose errors are drawn, the part of the profile zone common to
  a disc, the tooth-to-tooth part, the bores (Sobol' indices of groups of inputs,
  Saltelli's sampling, Saltelli's first-order and Jansen's total-effect estimators, SALib:
  docs/model.md §6.5, [16, 17]),
  with bootstrap intervals.
  First-order: the share a feature explains alone; total: with its interactions.
- :func:`contributions`: across the grades of a run, the shares of the profile grade, the
  bore grade and their interaction (two-way ANOVA, statsmodels).
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import statsmodels.formula.api as smf
from statsmodels.stats.anova import anova_lm

from ..mc.placing import GROUPS, layout, placement_of, places_from_uniform
from ..mc.yields import limits_of, passes


def contributions(samples: pd.DataFrame, metric: str) -> dict | None:
    """Shares of a metric's variance over the run: profile grade, bore grade, their
    interaction, and the scatter within a combination (two-way ANOVA, type II sums of
    squares, statsmodels). None when the run has fewer than two grades of either feature
    or the metric is not finite."""
    data = samples[["profile_grade", "bore_grade", metric]].rename(columns={metric: "y"})
    data = data[np.isfinite(data["y"])]
    if data["profile_grade"].nunique() < 2 or data["bore_grade"].nunique() < 2 or data["y"].var() == 0:
        return None
    model = smf.ols("y ~ C(profile_grade) * C(bore_grade)", data=data).fit()
    table = anova_lm(model, typ=2)
    ss = table["sum_sq"]
    total = float(ss.sum())
    names = {
        "C(profile_grade)": "profile",
        "C(bore_grade)": "bore",
        "C(profile_grade):C(bore_grade)": "interaction",
        "Residual": "within",
    }
    return {
        "metric": metric,
        "method": "two-way ANOVA (type II), statsmodels",
        "samples": len(data),
        "left_out": int(len(samples) - len(data)),
        "shares": {names[k]: float(v / total) for k, v in ss.items()},
    }


SOBOL_BASE = 1024  # base samples of the Sobol' design: BASE × (groups + 2) evaluations
SOBOL_GROUPS = ("common profile part", "tooth-to-tooth part", "bores", "ring pins", "output pins")
"""The feature groups of the Sobol' indices; a study with parts off their places adds theirs
(:data:`montecarlo.mc.placing.GROUPS`)."""
FLUCTUATION_CAP = 2.0  # fluctuation above this many times its limit enters the variance at it (∞ included)


def sobol_contributions(
    study, profile_grade: int, bore_grade: int, solver, base: int = SOBOL_BASE, loaded=None
) -> dict | None:
    """Sobol' indices of the feature groups for one combination (docs/model.md §6.5).

    ``loaded``: a loaded study's loaded fast solver, for its loaded lost motion and its
    loaded limits in whether a drive fails a limit.

    The inputs are the uniform variates the run's sampling maps into each zone (one for
    the part common to the disc, one per tooth, one per bore, one per toleranced ring pin
    and output pin, and those of the parts' places, :func:`montecarlo.mc.placing.layout`),
    mapped the same way, so the
    figures are those of the run's distribution. Each figure's variance: fluctuation
    (∞ taken as :data:`FLUCTUATION_CAP`), lost motion, and whether a drive fails a limit
    (the variance of a yield). None where nothing varies.
    """
    from SALib.analyze import sobol as analyze
    from SALib.sample import sobol as sample

    drive = study.drive
    z1, bores = drive.z1, drive.output.output_pins if drive.output is not None else 0
    share = study.tooth_to_tooth
    rings = drive.ring_pins if study.ring_pin_fit is not None else 0
    outputs = bores if study.output_pin_fit is not None else 0
    groups = [SOBOL_GROUPS[0], *[SOBOL_GROUPS[1]] * z1, *[SOBOL_GROUPS[2]] * bores, *[SOBOL_GROUPS[3]] * rings,
              *[SOBOL_GROUPS[4]] * outputs]  # fmt: skip
    pins_end = len(groups)
    for column, count in layout(study):
        groups += [GROUPS[column]] * count
    problem = {"num_vars": len(groups), "names": [f"u{i}" for i in range(len(groups))],
               "bounds": [[0.0, 1.0]] * len(groups), "groups": groups}  # fmt: skip
    u = sample.sample(problem, base, calc_second_order=False, seed=study.seed)
    u = np.clip(u, 0.0, np.nextafter(1.0, 0.0))  # quantiles take [0, 1)
    pz, bz = study.zones(profile_grade, bore_grade)
    profile = (
        study.profile_floor(profile_grade)
        + (1.0 - share) * pz * study.profile_distribution.quantile(u[:, :1])
        + share * pz * study.profile_distribution.quantile(u[:, 1 : 1 + z1])
    )
    first = 1 + z1 + bores
    bore = None
    if bores:
        bore = study.bore_offset(bore_grade) + bz * study.bore_distribution.quantile(u[:, 1 + z1 : first])
    ring = None
    if rings:
        low, high = study.ring_pin_range
        ring = low + (high - low) * study.distribution_of("ring_pin").quantile(u[:, first : first + rings])
    if outputs:
        low, high = study.output_pin_range
        spread = study.distribution_of("output_pin")
        bore = bore + low + (high - low) * spread.quantile(u[:, first + rings : pins_end])
    placement = placement_of(study, places_from_uniform(study, u[:, pins_end:])) if pins_end < len(groups) else None
    result = solver.solve(np.minimum(profile, solver.profile_limit), bore, ring_error=ring, placement=placement)
    cap = FLUCTUATION_CAP * study.limits.fluctuation_percent
    figures = {"fluctuation_percent": np.minimum(np.nan_to_num(result["fluctuation_percent"], nan=np.inf), cap)}
    if bores:
        figures["lost_motion_arcmin"] = result["lost_motion_arcmin"]
    if loaded is not None:  # every limit of a loaded study, the loaded ones too
        clipped = np.minimum(profile, loaded.profile_limit)
        result = {**result, **loaded.solve(clipped, bore, ring_error=ring, placement=placement)}
        figures["loaded_lost_motion_arcmin"] = result["loaded_lost_motion_arcmin"]
    failing = ~passes(study, pd.DataFrame({name: result[name] for name in limits_of(study)}))
    figures["fails_a_limit"] = failing.astype(float)
    names = list(dict.fromkeys(groups))  # SALib's order of the groups
    out = {}
    for name, y in figures.items():
        if not np.all(np.isfinite(y)) or np.var(y) == 0:
            out[name] = None
            continue
        with warnings.catch_warnings():
            # A group that moves nothing (output pins, for the fluctuation) leaves some
            # bootstrap resamples constant: its index is 0, which SALib warns of.
            warnings.filterwarnings("ignore", message="Constant values encountered", category=UserWarning)
            indices = analyze.analyze(problem, y, calc_second_order=False, conf_level=0.95, seed=study.seed)
        out[name] = {
            group: {
                "first": float(indices["S1"][k]), "first_conf": float(indices["S1_conf"][k]),
                "total": float(indices["ST"][k]), "total_conf": float(indices["ST_conf"][k]),
            }
            for k, group in enumerate(names)
        }  # fmt: skip
    if all(v is None for v in out.values()):
        return None
    return {
        "method": "Sobol' indices of feature groups: Saltelli's design, Saltelli's first-order and Jansen's "
        "total-effect estimators, 95 % bootstrap intervals (SALib)",
        "combination": [profile_grade, bore_grade],
        "evaluations": len(u),
        "groups": names,
        "metrics": out,
    }
