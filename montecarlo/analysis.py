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

import functools
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import statsmodels.api as sm
import statsmodels.formula.api as smf
from scipy.optimize import brentq
from statsmodels.stats.anova import anova_lm
from statsmodels.stats.proportion import proportion_confint
from statsmodels.tools.sm_exceptions import PerfectSeparationWarning

from .errors import InputError
from .geometry import Drive
from .kinematics import max_profile_error, solve
from .tolerances import bore_zone, profile_zone

# The paper's printed surfaces (Csobán 2022, eqs. 3 and 4): Δφ = a·Δd + b·Δd·d [rad, mm].
PAPER_SURFACES = {43: {"a": 1.1437, "b": -7686e-4}, 50: {"a": 1.3273, "b": -8458e-4}}
IT_GRADES = tuple(range(1, 19))


class AnalysisError(InputError):
    """A question this drive cannot answer (say, a limit the profile error alone breaks)."""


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


def paper_surface(drive: Drive) -> dict[str, float] | None:
    """The printed eq. 3 or 4 when ``drive`` is the seed's Table 1 drive, else None."""
    from .reproduce import table1_drive

    for z1, coefficients in PAPER_SURFACES.items():
        if drive == table1_drive(z1):
            return dict(coefficients)
    return None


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


@dataclass(frozen=True)
class Allowable:
    """An allowable tolerance and the coarsest IT grade inside it."""

    feature: str  # "bore" or "profile"
    criterion: str  # what limit, in words
    estimate_mm: float | None  # from the fitted surface (None where none applies)
    allowable_mm: float  # confirmed by the exact solver (or the Monte Carlo bisection)
    grade: int | None  # coarsest IT grade whose zone is inside the allowable
    grade_zone_mm: float | None
    grade_value: float | None  # the limited figure at that grade
    coarser_value: float | None  # and one grade coarser
    method: str
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _coarsest(zone, allowable: float, measure, limit: float) -> dict:
    """The coarsest grade whose zone ``zone(G)`` meets the limit, by the exact ``measure``.

    Returns the :class:`Allowable` fields ``grade, grade_zone_mm, grade_value,
    coarser_value`` (the measure at that grade and one grade coarser).
    """
    grades = [g for g in IT_GRADES if zone(g) is not None and zone(g) <= allowable * (1 + 1e-12)]
    for grade in sorted(grades, reverse=True):
        value = measure(zone(grade))
        if value <= limit:
            coarser = zone(grade + 1) if grade + 1 in IT_GRADES else None
            return {"grade": grade, "grade_zone_mm": zone(grade), "grade_value": value,
                    "coarser_value": measure(coarser) if coarser is not None else None}  # fmt: skip
    return {"grade": None, "grade_zone_mm": None, "grade_value": None, "coarser_value": None}


def _root(function, low: float, high: float, what: str) -> float:
    """The root of an increasing ``function`` in ``[low, high]``, widening ``high`` if needed."""
    f_low = function(low)
    if f_low > 0:
        raise AnalysisError(what)
    for _ in range(60):
        if function(high) > 0:
            return brentq(function, low, high, xtol=1e-12, rtol=1e-12)
        low, high = high, 2 * high
    raise AnalysisError(f"{what}: no bound found")


def allowable_bore(
    drive: Drive,
    profile_error_mm: float,
    *,
    lost_motion_arcmin: float | None = None,
    dphi_rad: float | None = None,
    grid: pd.DataFrame | None = None,
) -> Allowable:
    """Allowable radial bore clearance for a uniform profile error and a play limit.

    The fitted surface gives the first estimate; the exact solver then finds the root of
    ``figure(d, Δd) = limit`` (uniform worst case, every bore at ``Δd``) and checks the
    coarsest IT grade that fits, and one grade coarser.
    """
    if drive.output is None:
        raise AnalysisError("the drive has no output mechanism: there are no bores to tolerance")
    if (lost_motion_arcmin is None) == (dphi_rad is None):
        raise AnalysisError("give one limit: lost motion [arcmin] or Δφ [rad]")
    if profile_error_mm < 0 or profile_error_mm >= max_profile_error(drive):
        raise AnalysisError(f"profile error {profile_error_mm:g} mm is outside [0, e/2) for this drive")
    name, limit = ("lost_motion_arcmin", lost_motion_arcmin) if dphi_rad is None else ("dphi_rad", dphi_rad)
    if grid is None:
        d = profile_error_mm
        grid = uniform_grid(
            drive, [0.5 * d, d, 1.5 * d] if d > 0 else [0.0, 0.005, 0.01], [bore_zone(drive, g) for g in range(5, 10)]
        )
    if name == "dphi_rad":
        fit = fit_backlash_surface(grid)
        slope = fit.value("a") + fit.value("b") * profile_error_mm
        estimate = limit / slope if slope > 0 else None
    else:
        fit = fit_lost_motion_surface(grid)
        slope = fit.value("a") + fit.value("b") * profile_error_mm
        estimate = (limit - fit.value("c") * profile_error_mm) / slope if slope > 0 else None

    def measure(clearance: float) -> float:
        return float(getattr(solve(drive, profile_error_mm, clearance), name)[0])

    unit = "arcmin" if name == "lost_motion_arcmin" else "rad"
    words = f"{'lost motion' if name == 'lost_motion_arcmin' else 'Δφ'} ≤ {limit:g} {unit}"
    at_zero = measure(0.0)
    if at_zero > limit:
        raise AnalysisError(
            f"a profile error of {profile_error_mm * 1000:g} µm alone gives {words.split(' ≤')[0]} "
            f"{at_zero:.4g} {unit}, above the limit {limit:g}: no bore tolerance can meet it"
        )
    start = max(estimate or 0.0, 1e-4) * 1.2
    allowable = _root(lambda c: measure(c) - limit, 0.0, start, f"{words} is not reachable")
    return Allowable(
        feature="bore",
        criterion=f"{words}, profile error {profile_error_mm * 1000:g} µm on every tooth, every bore at the limit",
        estimate_mm=estimate,
        allowable_mm=allowable,
        **_coarsest(lambda g: _bore_zone_or_none(drive, g), allowable, measure, limit),
        method="fitted surface, then the exact solver's root (uniform worst case)",
        details={"fit": fit.as_dict(), "figure": name, "limit": limit, "at_zero_clearance": at_zero},
    )


def _bore_zone_or_none(drive: Drive, grade: int) -> float | None:
    try:
        return bore_zone(drive, grade)
    except InputError:
        return None


def _profile_zone_or_none(drive: Drive, grade: int) -> float | None:
    try:
        zone = profile_zone(drive, grade)
    except InputError:
        return None
    return zone if zone < max_profile_error(drive) else None


def allowable_profile(drive: Drive, fluctuation_percent: float) -> Allowable:
    """Allowable uniform profile error for a fluctuation limit (the paper's worst case)."""
    if fluctuation_percent <= 0:
        raise AnalysisError("the fluctuation limit must be positive")

    def measure(delta: float) -> float:
        return float(solve(drive, delta).fluctuation_percent[0])

    top = max_profile_error(drive) * (1 - 1e-9)
    if measure(top) <= fluctuation_percent:
        allowable = top
    else:
        allowable = brentq(lambda d: measure(d) - fluctuation_percent, 0.0, top, xtol=1e-12, rtol=1e-12)
    return Allowable(
        feature="profile",
        criterion=f"fluctuation ≤ {fluctuation_percent:g} %, the same error on every tooth",
        estimate_mm=None,
        allowable_mm=allowable,
        **_coarsest(lambda g: _profile_zone_or_none(drive, g), allowable, measure, fluctuation_percent),
        method="the exact solver's root (uniform worst case)",
    )


def allowable_for_yield(
    study,
    feature: str,
    *,
    profile_grade: int | None = None,
    bore_grade: int | None = None,
    samples: int = 400,
    progress=None,
) -> Allowable:
    """Allowable zone for the study's target yield under per-tooth (and per-bore) errors.

    The zone of ``feature`` ("profile" or "bore") is scaled with the other held at its
    grade; every width sees the same random numbers (common random numbers, the study's
    distributions and seed), so the yield falls monotonically as the zone widens. The
    widest zone whose Wilson lower bound reaches the target is found by bisection on the
    fast solver; the coarsest IT grade inside it is then checked, and one grade coarser.
    """
    from .audit import relative_difference
    from .engine import passes
    from .perturbation import PerturbationSolver
    from .sampling import block_generator, draw_block

    drive = study.drive
    limits = study.limits
    if feature == "bore" and (drive.output is None or limits.lost_motion_arcmin is None):
        raise AnalysisError("a bore tolerance for a yield needs bores and a lost-motion limit in the study")
    fixed = profile_grade if feature == "bore" else bore_grade
    if fixed is None:
        fixed = (study.profile_grades if feature == "bore" else study.bore_grades)[0]
    bores = drive.output.output_pins if drive.output is not None else 0
    generator = block_generator(study.seed, 1, 1, 10**8)
    unit = draw_block(
        generator,
        samples,
        drive.z1,
        bores,
        1.0,
        1.0,
        study.profile_distribution,
        study.bore_distribution,
        study.tooth_to_tooth,
        0.0,
    )
    zone_of = (
        (lambda g: _bore_zone_or_none(drive, g)) if feature == "bore" else (lambda g: _profile_zone_or_none(drive, g))
    )
    alpha = 1 - limits.confidence

    if feature == "bore":
        fixed_zone = profile_zone(drive, fixed)
        top = 4 * max(z for g in range(5, 12) if (z := zone_of(g)) is not None)
        solver = PerturbationSolver(drive, study.profile_modification + fixed_zone)
    else:
        fixed_zone = bore_zone(drive, fixed) if bores else 0.0
        # Per-tooth errors seldom allow a wider zone than a few times the uniform worst case.
        uniform = allowable_profile(drive, limits.fluctuation_percent).allowable_mm
        top = min((max_profile_error(drive) - study.profile_modification) * 0.9, 3 * uniform)
        solver = PerturbationSolver(drive, study.profile_modification + top)

    @functools.cache  # the grade checks and the exact check revisit widths the bisection saw
    def metrics(width: float) -> dict:
        pz, bz = (fixed_zone, width) if feature == "bore" else (width, fixed_zone)
        profile = study.profile_modification + pz * unit.profile
        clearance = bz * unit.bore + drive.designed_bore_clearance if bores else None
        return solver.solve(np.minimum(profile, solver.profile_limit), clearance)

    evaluated = 0

    def lower_bound(width: float) -> tuple[float, float]:
        nonlocal evaluated
        result = metrics(width)
        frame = pd.DataFrame({k: result[k] for k in ("fluctuation_percent", "lost_motion_arcmin")})
        passed = int(passes(study, frame).sum())
        low, _ = proportion_confint(passed, samples, alpha=alpha, method="wilson")
        evaluated += 1
        if progress:  # 12 widths of the bisection, then about 3 for the grades
            progress(
                f"step {evaluated} of about 15: {feature} zone {width * 1000:.3g} µm, {samples} samples: "
                f"yield {passed / samples:.1%}, lower bound {low:.1%}"
            )
        return float(low), passed / samples

    target = limits.target_yield
    lo, hi = top * 2.0**-12, top
    if lower_bound(lo)[0] < target:
        raise AnalysisError(
            f"even a {feature} zone of {lo * 1000:.3g} µm misses a yield of {target:.0%} with the "
            f"{'profile' if feature == 'bore' else 'bores'} at IT{fixed}"
        )
    if lower_bound(hi)[0] >= target:
        lo = hi
    else:
        for _ in range(10):  # in log width: 12 octaves to 1/85 of an octave, well inside a grade step
            middle = math.sqrt(lo * hi)
            if lower_bound(middle)[0] >= target:
                lo = middle
            else:
                hi = middle
    allowable = lo
    # The yield's lower bound must reach the target: "measure ≤ limit" on its negative.
    grading = _coarsest(zone_of, allowable, lambda z: -lower_bound(z)[0], -target)
    for key in ("grade_value", "coarser_value"):
        grading[key] = -grading[key] if grading[key] is not None else None
    grade_zone = grading["grade_zone_mm"]
    # Confirm the fast path at the chosen grade with the exact solver on 20 of its samples.
    confirmation = None
    if grade_zone is not None:
        rows = np.arange(min(20, samples))
        pz, bz = (fixed_zone, grade_zone) if feature == "bore" else (grade_zone, fixed_zone)
        fast = metrics(grade_zone)
        exact = solve(
            drive, study.profile_modification + pz * unit.profile[rows], bz * unit.bore[rows] if bores else None
        )
        gaps = {}
        for name in ("fluctuation_percent", "lost_motion_arcmin"):
            difference = relative_difference(fast[name][rows], getattr(exact, name))
            gaps[name] = float(np.nanmax(difference, initial=0.0))
        confirmation = {"samples": int(rows.size), "largest_relative_difference": gaps}
    return Allowable(
        feature=feature,
        criterion=(
            f"yield ≥ {target:.0%} at {limits.confidence:.0%} confidence (Wilson lower bound) against the study's "
            f"limits, {'profile' if feature == 'bore' else 'bores'} at IT{fixed}"
        ),
        estimate_mm=None,
        allowable_mm=allowable,
        **grading,
        method=f"bisection on the fast solver with {samples} common random samples, exact solver check",
        details={"samples": samples, "exact_check": confirmation},
    )


# --------------------------------------------------------------------------- decisions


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


def stack_views(study, profile_grade: int, bore_grade: int, cell: dict | None = None) -> dict:
    """Worst-case, RSS and Monte Carlo views of one combination, as a tolerance engineer reads them.

    * worst case: every tooth at ``δ_max`` and every bore at ``Δd_max`` (the paper's case);
    * RSS: the profile-only and bore-only worst cases combined root-sum-square (lost
      motion; the fluctuation has one contributor, so RSS equals worst case);
    * Monte Carlo: the run's median, 95 % quantile and maximum.
    """
    drive = study.drive
    pz, bz = study.zones(profile_grade, bore_grade)
    d = study.profile_modification + pz
    bores = drive.output is not None
    both = solve(drive, d, bz if bores else None)
    views = {"worst_case": {"fluctuation_percent": float(both.fluctuation_percent[0])}}
    if bores:
        views["worst_case"]["lost_motion_arcmin"] = float(both.lost_motion_arcmin[0])
        base = solve(drive, study.profile_modification, 0.0).lost_motion_arcmin[0]
        profile_only = solve(drive, d, 0.0).lost_motion_arcmin[0] - base
        bore_only = solve(drive, study.profile_modification, bz).lost_motion_arcmin[0] - base
        views["rss"] = {
            "fluctuation_percent": views["worst_case"]["fluctuation_percent"],
            "lost_motion_arcmin": float(base + math.hypot(profile_only, bore_only)),
            "lost_motion_profile_arcmin": float(profile_only),
            "lost_motion_bore_arcmin": float(bore_only),
        }
    else:
        views["rss"] = {"fluctuation_percent": views["worst_case"]["fluctuation_percent"]}
    if cell is not None:
        views["monte_carlo"] = {
            name: {q: cell.get(f"{name}_{q}") for q in ("p50", "p95", "max")}
            for name in ("fluctuation_percent", "lost_motion_arcmin")
        }
    return views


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


# --------------------------------------------------------------------------- a run's analysis


def _grade_span(grades: Sequence[int], zone) -> list[float]:
    """Zones of the study's grades widened by one grade each side (at least three sizes)."""
    span = range(max(1, min(grades) - 1), min(18, max(grades) + 1) + 1)
    return sorted({z for g in span if (z := zone(g)) is not None})


def analyse_run(study, cells: list[dict], samples: pd.DataFrame, chosen: dict | None) -> dict:
    """Everything :mod:`montecarlo.report` shows beyond the cells, for ``summary.json``.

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

    profile_sizes = [
        study.profile_modification + z
        for z in _grade_span(study.profile_grades, lambda g: _profile_zone_or_none(drive, g))
    ]
    profile_sizes = [d for d in profile_sizes if d < max_profile_error(drive)]
    surfaces: dict = {}
    allowable: dict = {}
    if drive.output is not None:
        bore_sizes = _grade_span(study.bore_grades, lambda g: _bore_zone_or_none(drive, g))
        grid = uniform_grid(drive, profile_sizes, bore_sizes)
        surfaces["grid"] = grid.to_dict(orient="records")
        surfaces["dphi"] = fit_backlash_surface(grid).as_dict()
        surfaces["lost_motion"] = fit_lost_motion_surface(grid).as_dict()
        surfaces["paper"] = paper_surface(drive)
        if study.limits.lost_motion_arcmin is not None:
            d = study.profile_modification + profile_zone(drive, cell["profile_grade"])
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


def ratio_curves(study, worst_profile_error: Sequence[float], cell: dict) -> pd.DataFrame:
    """Transmission ratio and error over one input turn, by the exact solver (the paper's Fig. 2).

    Two curves for one combination: its worst Monte Carlo sample (largest fluctuation)
    and the uniform worst case (every tooth at the zone limit; one pitch repeated).
    """
    from .kinematics import ARCSEC_PER_RAD

    drive = study.drive
    pg, bg = cell["profile_grade"], cell["bore_grade"]
    curves = []
    sample = solve(drive, np.asarray(worst_profile_error, float)[None, :])
    curves.append(("worst sample", np.atleast_2d(sample.input_angle)[0], sample.ratio[0], sample.transmission_error[0]))
    delta = study.profile_modification + study.zones(pg, bg)[0]
    uniform = solve(drive, delta)
    pitches = drive.ring_pins
    angle = (uniform.input_angle[:-1][None, :] + 2 * np.pi / pitches * np.arange(pitches)[:, None]).ravel()
    angle = np.append(angle, 2 * np.pi)
    ratio = np.append(np.tile(uniform.ratio[0][:-1], pitches), uniform.ratio[0][-1])
    te = np.append(np.tile(uniform.transmission_error[0][:-1], pitches), uniform.transmission_error[0][-1])
    curves.append(("uniform worst case", angle, ratio, te))
    frames = []
    for name, phi, i_ratio, error in curves:
        finite = np.isfinite(error)
        reference = np.mean(error[finite]) if finite.any() else 0.0
        frames.append(
            pd.DataFrame(
                {
                    "curve": name,
                    "profile_grade": pg,
                    "bore_grade": bg,
                    "sample": int(cell["worst_sample"]) if name == "worst sample" else -1,
                    "input_angle_deg": np.degrees(phi),
                    "ratio": i_ratio,
                    "te_arcsec": (error - reference) * ARCSEC_PER_RAD,
                }
            )
        )
    return pd.concat(frames, ignore_index=True)


def reproduction_rows() -> list[dict]:
    """The seed's Tables 9–13 computed beside the printed values (``montecarlo reproduce``)."""
    from .reproduce import cell_row, reproduce

    return [cell_row(c) for c in reproduce()]


# --------------------------------------------------------------------------- worst case inside the zone


def _patterns(z1: int) -> dict[str, np.ndarray]:
    """Structured profile-error patterns, as fractions of the zone, tooth by tooth."""
    j = np.arange(z1)
    return {
        "uniform at the zone limit (the paper's case)": np.ones(z1),
        "alternating thick and thin teeth": (j % 2).astype(float),
        "alternating thin and thick teeth": 1.0 - j % 2,
        "one tooth without error, the rest at the limit": np.where(j == 0, 0.0, 1.0),
        "one tooth at the limit, the rest without error": np.where(j == 0, 1.0, 0.0),
        "two at the limit, two without error": ((j // 2) % 2).astype(float),
        "every third tooth at the limit": (j % 3 == 0).astype(float),
        "every third tooth without error": (j % 3 != 0).astype(float),
        "half the disc at the limit": (j < z1 // 2).astype(float),
        "a ramp over the disc": j / max(1, z1 - 1),
        "one sine period over the disc": 0.5 + 0.5 * np.sin(2 * np.pi * j / z1),
    }


def worst_case_search(study, profile_grade: int, bore_grade: int, solver=None, starts=None, steps: int = 6) -> dict:
    """The error pattern inside the zones that maximises fluctuation, and lost motion.

    Structured patterns first (alternating thick and thin teeth and the like, every
    bore at its limit), plus any ``starts`` (say the Monte Carlo's worst samples); then a
    greedy local search from the best: each step tries moving every feature to the other
    end of its zone, one at a time, and keeps the best move, until no move helps or
    ``steps`` are spent. Candidates go through the fast solver in batches (moves it cannot
    vouch for are passed over); the winners are confirmed by the exact solver.
    """
    from .perturbation import PerturbationSolver

    drive = study.drive
    z1 = drive.z1
    bores = drive.output.output_pins if drive.output is not None else 0
    pz, bz = study.zones(profile_grade, bore_grade)
    offset = study.profile_modification
    if solver is None or solver.profile_limit < offset + pz:
        solver = PerturbationSolver(drive, offset + pz)
    patterns = {name: np.concatenate([p, np.ones(bores)]) for name, p in _patterns(z1).items()}
    if bores:
        patterns["uniform profile at the limit, alternating bores"] = np.concatenate(
            [np.ones(z1), np.arange(bores) % 2]
        )
    for k, start in enumerate(starts or []):
        profile = np.clip((np.asarray(start[0], float) - offset) / pz, 0, 1) if pz > 0 else np.zeros(z1)
        bore = np.clip(np.asarray(start[1], float) / bz, 0, 1) if bores and bz > 0 else np.ones(bores)
        patterns[f"Monte Carlo sample {start[2]}" if len(start) > 2 else f"start {k}"] = np.concatenate([profile, bore])
    evaluations = 0

    def evaluate(fractions: np.ndarray, fallback: bool = True) -> dict:
        nonlocal evaluations
        evaluations += len(fractions)
        profile = offset + pz * fractions[:, :z1]
        clearance = bz * fractions[:, z1:] + drive.designed_bore_clearance if bores else None
        return solver.solve(np.minimum(profile, solver.profile_limit), clearance, fallback=fallback)

    names = list(patterns)
    table = np.array([patterns[n] for n in names])
    first = evaluate(table)
    uniform = solve(drive, offset + pz, bz if bores else None)  # the paper's case, exactly
    out: dict = {"profile_grade": profile_grade, "bore_grade": bore_grade}
    for metric in ("fluctuation_percent", "lost_motion_arcmin"):
        if metric == "lost_motion_arcmin" and not bores:
            continue
        values = np.nan_to_num(first[metric], nan=-np.inf)
        best = int(np.argmax(values))
        current, value, label = table[best].copy(), float(values[best]), names[best]
        taken = 0
        size = z1 + (bores if metric == "lost_motion_arcmin" else 0)
        while taken < steps and math.isfinite(value):
            moves = np.repeat(current[None, :], size, axis=0)
            moves[np.arange(size), np.arange(size)] = np.where(current[:size] >= 0.5, 0.0, 1.0)
            # Moves the tables cannot vouch for are passed over (the exact solver would
            # cost seconds each); the pattern kept is confirmed exactly below.
            tried = np.nan_to_num(evaluate(moves, fallback=False)[metric], nan=-np.inf)
            k = int(np.argmax(tried))
            if not tried[k] > value * (1 + 1e-9):
                break
            current, value, taken = moves[k], float(tried[k]), taken + 1
        if taken:
            label = f"{label}, then {taken} local move{'s' if taken > 1 else ''}"
        profile = offset + pz * current[:z1]
        clearance = bz * current[z1:] if bores else None
        exact = float(getattr(solve(drive, profile[None, :], clearance[None, :] if bores else None), metric)[0])
        out[metric] = {
            "uniform": float(getattr(uniform, metric)[0]),
            "search": exact,
            "pattern": label,
            "profile_error_mm": profile.tolist(),
            "bore_error_mm": clearance.tolist() if bores else None,
        }
    out["evaluations"] = evaluations
    out["patterns_tried"] = names
    return out
