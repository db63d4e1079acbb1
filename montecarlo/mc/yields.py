"""Yields per grade combination: which samples pass the limits, and each combination's yield
with its confidence interval (Wilson for random sampling, Student t over the scrambled
Sobol' replicates) and the quantiles of its figures.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from statsmodels.stats.proportion import proportion_confint

from .sampling import BLOCK
from .study import Study


def passes(study: Study, frame: pd.DataFrame) -> np.ndarray:
    """Whether each sample meets the study's limits."""
    ok = frame["fluctuation_percent"].to_numpy() <= study.limits.fluctuation_percent
    if study.limits.lost_motion_arcmin is not None:
        ok &= frame["lost_motion_arcmin"].to_numpy() <= study.limits.lost_motion_arcmin
    return ok


def summarise(study: Study, samples: pd.DataFrame) -> list[dict]:
    """Per grade combination: yield with its Wilson interval, quantiles, worst sample, cost."""
    alpha = 1.0 - study.limits.confidence
    cells = []
    for (pg, bg), group in samples.groupby(["profile_grade", "bore_grade"], sort=True):
        n = len(group)
        passed = int(group["passed"].sum())
        low, high = proportion_confint(passed, n, alpha=alpha, method="wilson")
        cell = {
            "profile_grade": int(pg),
            "bore_grade": int(bg),
            "samples": n,
            "passed": passed,
            "yield": passed / n,
            "yield_ci_low": float(low),
            "yield_ci_high": float(high),
            "cost": study.cost(int(pg), int(bg)),
            "exact_share": float(group["exact"].mean()),
        }
        if "audited" in group:  # the run-time audit (montecarlo.mc.audit)
            cell.update(audited=int(group["audited"].sum()), corrected=int(group["corrected"].sum()))
        if study.sampling == "sobol":  # the replicates' interval replaces Wilson's, which is kept
            cell.update(yield_wilson_low=cell["yield_ci_low"], yield_wilson_high=cell["yield_ci_high"])
            cell.update(_replicate_interval(group, alpha))
        for name in ("fluctuation_percent", "lost_motion_arcmin", "te_pp_arcsec"):
            values = group[name].to_numpy()
            if np.all(np.isnan(values)):
                cell.update({f"{name}_p50": None, f"{name}_p95": None, f"{name}_max": None})
                continue
            cell[f"{name}_p50"] = float(np.nanquantile(values, 0.5))
            cell[f"{name}_p95"] = float(np.nanquantile(values, 0.95))
            cell[f"{name}_max"] = float(np.nanmax(values))
        worst = group["fluctuation_percent"].to_numpy()
        cell["worst_sample"] = int(group["sample"].to_numpy()[np.argmax(np.nan_to_num(worst, posinf=np.inf))])
        cells.append(cell)
    return cells


def _replicate_interval(group: pd.DataFrame, alpha: float) -> dict:
    """Randomised QMC: each block of :data:`BLOCK` samples is an independent scrambled
    Sobol' replicate; the yield's error estimate is the spread of the block yields, and
    its interval a Student t interval over the replicates (it replaces Wilson's, which
    assumes independent samples)."""
    from scipy.stats import t

    blocks = group["sample"].to_numpy() // BLOCK
    passed = group["passed"].to_numpy()
    estimates = np.array([passed[blocks == b].mean() for b in np.unique(blocks)])
    r = estimates.size
    mean = float(passed.mean())
    se = float(estimates.std(ddof=1) / math.sqrt(r)) if r > 1 else math.inf
    half = float(t.ppf(1 - alpha / 2, r - 1)) * se if r > 1 else math.inf
    return {
        "replicates": int(r),
        "yield_qmc_se": se,
        "yield_ci_low": max(0.0, mean - half),
        "yield_ci_high": min(1.0, mean + half),
    }
