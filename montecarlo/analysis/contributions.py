"""Which feature's tolerance the spread of a figure comes from: shares of its variance over a
run (two-way ANOVA, statsmodels).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import statsmodels.formula.api as smf
from statsmodels.stats.anova import anova_lm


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
