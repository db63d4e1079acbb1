"""Analysis and decisions: fitted surfaces, allowable tolerances, the cheapest grade, a quote.

Everything here works from two kinds of numbers:

* uniform worst-case grids from the exact solver (every tooth at ``δ``, every bore at
  ``Δd``: the paper's convention), for the regression surfaces and the worst-case views;
* the Monte Carlo cells of a run (``summary.json``), for yields, the yield model, the
  cheapest grade, the one-off quote and the variance contributions.

Regression is by statsmodels throughout; each fit keeps its coefficients with 95 %
intervals, R² and residuals, so a report can show them beside the paper's eqs. 3 and 4.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import statsmodels.api as sm
import statsmodels.formula.api as smf
from statsmodels.tools.sm_exceptions import PerfectSeparationWarning

from ..errors import AnalysisError
from ..model.geometry import Drive
from ..model.kinematics import max_profile_error, solve
from ..model.tolerances import profile_zone

# --------------------------------------------------------------------------- fits


@dataclass(frozen=True)
class Fit:
    """A least-squares fit: coefficients with intervals, R², residuals."""

    formula: str
    coefficients: dict[str, dict[str, float]]  # name: value, stderr, ci_low, ci_high
    rsquared: float
    rsquared_kind: str  # "centred" or "uncentred (no intercept)"
    residuals: np.ndarray
    fitted: np.ndarray
    observations: int
    level: float = 0.95

    def value(self, name: str) -> float:
        return self.coefficients[name]["value"]

    def as_dict(self) -> dict:
        return {
            "formula": self.formula,
            "coefficients": self.coefficients,
            "rsquared": self.rsquared,
            "rsquared_kind": self.rsquared_kind,
            "observations": self.observations,
            "confidence": self.level,
            "residual_max_abs": float(np.max(np.abs(self.residuals), initial=0.0)),
            "residual_rms": float(np.sqrt(np.mean(self.residuals**2))) if self.residuals.size else 0.0,
        }


def _fit(formula: str, data: pd.DataFrame, names: dict[str, str], level: float = 0.95) -> Fit:
    result = smf.ols(formula, data=data).fit()
    interval = result.conf_int(alpha=1 - level)
    coefficients = {
        names.get(term, term): {
            "value": float(result.params[term]),
            "stderr": float(result.bse[term]),
            "ci_low": float(interval.loc[term, 0]),
            "ci_high": float(interval.loc[term, 1]),
        }
        for term in result.params.index
    }
    centred = "Intercept" in result.params.index
    return Fit(
        formula=formula,
        coefficients=coefficients,
        rsquared=float(result.rsquared),
        rsquared_kind="centred" if centred else "uncentred (no intercept)",
        residuals=np.asarray(result.resid, dtype=float),
        fitted=np.asarray(result.fittedvalues, dtype=float),
        observations=int(result.nobs),
        level=level,
    )


def uniform_grid(drive: Drive, profile_errors: Sequence[float], bore_errors: Sequence[float]) -> pd.DataFrame:
    """Exact uniform worst cases on a grid: every tooth at ``d``, every bore at ``Δd``.

    Returns one row per ``(profile_error_mm, bore_error_mm)`` with ``dphi_rad``,
    ``phi0_rad``, ``lost_motion_arcmin`` and ``fluctuation_percent``.
    """
    bores = np.asarray(bore_errors if len(bore_errors) else [0.0], float)
    d, dd = np.meshgrid(np.asarray(profile_errors, float), bores, indexing="ij")
    d, dd = d.ravel(), dd.ravel()
    result = solve(drive, d, dd if drive.output is not None else None)
    return pd.DataFrame(
        {
            "profile_error_mm": d,
            "bore_error_mm": dd,
            "phi0_rad": result.phi0_rad,
            "dphi_rad": result.dphi_rad,
            "lost_motion_arcmin": result.lost_motion_arcmin,
            "fluctuation_percent": result.fluctuation_percent,
        }
    )


def fit_backlash_surface(grid: pd.DataFrame, response: str = "dphi_rad") -> Fit:
    """The paper's surface ``Δφ = a·Δd + b·Δd·d`` (no intercept), by OLS."""
    return _fit(
        f"{response} ~ 0 + bore_error_mm + bore_error_mm:profile_error_mm",
        grid,
        {"bore_error_mm": "a", "bore_error_mm:profile_error_mm": "b"},
    )


def fit_lost_motion_surface(grid: pd.DataFrame) -> Fit:
    """``LM = c·d + a·Δd + b·Δd·d`` [arcmin, mm]: tooth play, bore play and their coupling."""
    return _fit(
        "lost_motion_arcmin ~ 0 + profile_error_mm + bore_error_mm + bore_error_mm:profile_error_mm",
        grid,
        {"profile_error_mm": "c", "bore_error_mm": "a", "bore_error_mm:profile_error_mm": "b"},
    )


def fit_fluctuation_model(cells: pd.DataFrame) -> Fit:
    """``ln f = k + p·ln δ + q·ln m + r·ln z1`` across drives (Tables 9–12-style grids).

    ``cells`` has ``fluctuation_percent, profile_error_mm, module_mm, z1``; cells with a
    zero or unbounded fluctuation are left out.
    """
    data = cells[np.isfinite(cells["fluctuation_percent"]) & (cells["fluctuation_percent"] > 0)]
    data = data.assign(
        ln_f=np.log(data["fluctuation_percent"]),
        ln_delta=np.log(data["profile_error_mm"]),
        ln_m=np.log(data["module_mm"]),
        ln_z1=np.log(data["z1"].astype(float)),
    )
    return _fit("ln_f ~ ln_delta + ln_m + ln_z1", data, {"Intercept": "k", "ln_delta": "p", "ln_m": "q", "ln_z1": "r"})


def fluctuation_grid(
    modules: Sequence[float] = (1.0, 2.0, 3.0, 5.0),
    tooth_counts: Sequence[int] = (9, 25, 43, 53, 117),
    grades: Sequence[int] = (5, 6, 7, 8, 9),
    addendum_factor: float = 0.3,
) -> pd.DataFrame:
    """Exact uniform fluctuation on the grid of the paper's Tables 9–12 (docs/model.md §9)."""
    rows = []
    for m in modules:
        for z1 in tooth_counts:
            drive = Drive.from_module(z1, m, addendum_factor, 1.0)
            deltas = np.array([profile_zone(drive, g) for g in grades])
            keep = deltas < max_profile_error(drive)
            result = solve(drive, deltas[keep])
            for g, delta, f in zip(np.asarray(grades)[keep], deltas[keep], result.fluctuation_percent, strict=True):
                rows.append(
                    {"module_mm": m, "z1": z1, "grade": int(g), "profile_error_mm": delta, "fluctuation_percent": f}
                )
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class YieldModel:
    """Binomial GLM (logit) of the pass rate against the log zone widths."""

    coefficients: dict[str, dict[str, float]]
    terms: tuple[str, ...]
    deviance: float
    observations: int
    note: str | None = None
    _params: np.ndarray = field(default=None, repr=False, compare=False)

    def predict(self, profile_zone_mm: float, bore_zone_mm: float | None = None) -> float:
        if self._params is None:
            raise AnalysisError("the yield model could not be fitted: " + (self.note or "no data"))
        x = [1.0, math.log(profile_zone_mm)]
        if "ln_bore_zone" in self.terms:
            x.append(math.log(bore_zone_mm))
        eta = float(np.dot(self._params, x))
        return 1.0 / (1.0 + math.exp(-eta))

    def as_dict(self) -> dict:
        return {
            "family": "binomial, logit link",
            "formula": "logit(yield) ~ " + " + ".join(self.terms[1:]),
            "coefficients": self.coefficients,
            "deviance": self.deviance,
            "observations": self.observations,
            "note": self.note,
        }


def fit_yield_model(cells: Sequence[dict], study) -> YieldModel:
    """Fit the pass counts of a run's cells against ``ln δ_max`` (and ``ln Δd_max``)."""
    table = pd.DataFrame(cells)
    zones = [study.zones(int(p), int(b)) for p, b in zip(table["profile_grade"], table["bore_grade"], strict=True)]
    table["ln_profile_zone"] = np.log([z[0] for z in zones])
    terms = ["const", "ln_profile_zone"]
    if (
        study.drive.output is not None
        and study.limits.lost_motion_arcmin is not None
        and len(set(table["bore_grade"])) > 1
    ):
        table["ln_bore_zone"] = np.log([z[1] for z in zones])
        terms.append("ln_bore_zone")
    endog = np.column_stack([table["passed"], table["samples"] - table["passed"]])
    exog = sm.add_constant(table[terms[1:]].to_numpy(), has_constant="add")
    if exog.shape[0] <= exog.shape[1] or np.all(endog[:, 1] == 0) or np.all(endog[:, 0] == 0):
        return YieldModel({}, tuple(terms), math.nan, len(table), "every sample passed, or none did, or too few cells")
    with warnings.catch_warnings():
        warnings.simplefilter("error", PerfectSeparationWarning)
        try:
            result = sm.GLM(endog, exog, family=sm.families.Binomial()).fit()
        except (PerfectSeparationWarning, np.linalg.LinAlgError, ValueError) as error:
            return YieldModel({}, tuple(terms), math.nan, len(table), f"not identifiable ({error})")
    interval = result.conf_int(alpha=0.05)
    coefficients = {
        name: {
            "value": float(result.params[i]),
            "stderr": float(result.bse[i]),
            "ci_low": float(interval[i, 0]),
            "ci_high": float(interval[i, 1]),
        }
        for i, name in enumerate(terms)
    }
    return YieldModel(coefficients, tuple(terms), float(result.deviance), len(table), None, np.asarray(result.params))


# --------------------------------------------------------------------------- allowable tolerances


# --------------------------------------------------------------------------- decisions


# --------------------------------------------------------------------------- a run's analysis


# --------------------------------------------------------------------------- worst case inside the zone
