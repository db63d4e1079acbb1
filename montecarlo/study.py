"""Study files (TOML): what to sample, against which limits, at what cost.

A study is data, never code: it is parsed with :mod:`tomllib` and every key is
checked. Any problem raises :class:`StudyError` with one line naming the file, the key
and what is wrong. Tables and keys::

    [study]       name, title, seed, samples (per grade combination)
    [drive]       z1, module_mm, addendum_factor, pin_factor (or pin_circle_radius_mm,
                  eccentricity_mm, pin_radius_mm); output_pins, output_pin_diameter_mm,
                  bolt_circle_diameter_mm, bore_diameter_mm; profile_modification_mm
    [tolerances]  profile_grades, bore_grades, distribution, cp, cpk, tooth_to_tooth,
                  bore_distribution, empirical_profile, empirical_bore
    [limits]      fluctuation_percent, lost_motion_arcmin, target_yield, confidence
    [cost]        profile (grade -> relative cost), bore (grade -> relative cost)
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from .errors import InputError
from .geometry import Drive, GeometryError, OutputMechanism
from .kinematics import max_profile_error
from .sampling import BLOCK, SAMPLING_METHODS, Distribution, read_fractions
from .text import ENCODING
from .tolerances import ToleranceError, bore_zone, grade_name, profile_zone

MAX_SAMPLES = 10_000_000
MAX_COST = 1e9  # a relative cost; sums and quotes of such numbers stay finite
_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")

_KEYS = {
    "study": {"name", "title", "seed", "samples"},
    "drive": {
        "z1", "module_mm", "addendum_factor", "pin_factor", "pin_circle_radius_mm", "eccentricity_mm",
        "pin_radius_mm", "output_pins", "output_pin_diameter_mm", "bolt_circle_diameter_mm", "bore_diameter_mm",
        "profile_modification_mm",
    },
    "tolerances": {
        "profile_grades", "bore_grades", "distribution", "cp", "cpk", "tooth_to_tooth", "bore_distribution",
        "empirical_profile", "empirical_bore", "sampling",
    },
    "limits": {"fluctuation_percent", "lost_motion_arcmin", "target_yield", "confidence"},
    "cost": {"profile", "bore"},
}  # fmt: skip
_REQUIRED = {"study": ("name", "seed", "samples"), "drive": ("z1",), "tolerances": ("profile_grades", "bore_grades")}


def default_cost(grade: int | str) -> float:
    """Relative cost of an IT grade: ``2^((9 − G)/2)``, IT9 = 1.

    A rule of thumb for machining: each grade finer costs about √2 times more (IT7 twice
    IT9, IT5 four times). Override it per study in ``[cost]`` with quoted prices.
    """
    number = grade_name(grade)[2:]
    value = {"01": -1.0, "0": 0.0}.get(number)
    return 2.0 ** ((9.0 - (float(number) if value is None else value)) / 2.0)


class StudyError(InputError):
    """A bad study file; the message is one line naming file and key."""


@dataclass(frozen=True)
class Limits:
    """Acceptance limits and the yield target."""

    fluctuation_percent: float
    lost_motion_arcmin: float | None
    target_yield: float
    confidence: float


@dataclass(frozen=True)
class Study:
    """A validated study."""

    path: Path
    text: str
    name: str
    title: str
    seed: int
    samples: int
    drive: Drive
    profile_modification: float
    profile_grades: tuple[int, ...]
    bore_grades: tuple[int, ...]
    profile_distribution: Distribution
    bore_distribution: Distribution
    tooth_to_tooth: float
    limits: Limits
    profile_cost: dict[int, float]
    bore_cost: dict[int, float]
    sampling: str = "random"  # "random" (pseudo-random) or "sobol" (randomised quasi-Monte Carlo)

    @property
    def digest(self) -> str:
        """SHA-256 of the study file's text, the study's identity in provenance."""
        return hashlib.sha256(self.text.encode("utf-8")).hexdigest()

    def zones(self, profile_grade: int, bore_grade: int) -> tuple[float, float]:
        """``(δ_max, Δd_max)`` of a grade combination [mm]."""
        bore = bore_zone(self.drive, bore_grade) if self.drive.output is not None else 0.0
        return profile_zone(self.drive, profile_grade), bore

    @property
    def profile_limit(self) -> float:
        """Largest profile error any sample can have [mm] (for the fast solver's tables)."""
        return self.profile_modification + max(profile_zone(self.drive, g) for g in self.profile_grades)

    def cost(self, profile_grade: int, bore_grade: int) -> float:
        return self.profile_cost[profile_grade] + self.bore_cost[bore_grade]

    def replace(self, **changes) -> Study:
        from dataclasses import replace

        return replace(self, **changes)

    def with_samples(self, samples: int, option: str = "--samples") -> Study:
        """This study with ``samples`` per combination, checked as the file's value is."""
        problem = samples_problem(self.sampling, samples)
        if problem:
            raise StudyError(f"{option}: {problem} ({self.path} samples with {self.sampling!r})")
        return self.replace(samples=samples)


def samples_problem(sampling: str, samples: int) -> str | None:
    """Why ``samples`` per combination cannot be run with ``sampling``, or None."""
    if not 1 <= samples <= MAX_SAMPLES:
        return f"must be between 1 and {MAX_SAMPLES:,}, got {samples}"
    if sampling == "sobol" and samples < 2 * BLOCK:
        return (
            f"sampling = 'sobol' needs at least {2 * BLOCK:,} samples (two scrambled blocks of {BLOCK}, "
            f"whose spread is the error estimate), got {samples:,}"
        )
    return None


class _Reader:
    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, message: str) -> StudyError:
        return StudyError(f"{self.path}: {key}: {message}")

    def number(self, table: dict, section: str, key: str, *, positive: bool = True, default=None) -> float | None:
        if key not in table:
            if default is None:
                return None
            return default
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(f"{section}.{key}", f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise self.fail(f"{section}.{key}", f"must be finite, got {value!r}")
        if positive and value <= 0:
            raise self.fail(f"{section}.{key}", f"must be positive, got {value!r}")
        return float(value)

    def integer(self, table: dict, section: str, key: str) -> int:
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(f"{section}.{key}", f"must be a whole number, got {value!r}")
        return value

    def grades(self, table: dict, section: str, key: str) -> tuple[int, ...]:
        value = table[key]
        if not isinstance(value, list) or not value:
            raise self.fail(f"{section}.{key}", f"must be a non-empty list of IT grades, got {value!r}")
        grades = []
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, str)):
                raise self.fail(f"{section}.{key}", f"{item!r} is not an IT grade")
            try:
                name = grade_name(item)
            except ToleranceError as error:
                raise self.fail(f"{section}.{key}", str(error)) from None
            number = name[2:]
            if number in ("01", "0"):
                raise self.fail(f"{section}.{key}", f"{name} is not supported here; use IT1 to IT18")
            grades.append(int(number))
        if len(set(grades)) != len(grades):
            raise self.fail(f"{section}.{key}", "lists a grade twice")
        return tuple(sorted(grades))


def load_study(path: str | Path) -> Study:
    """Read and validate a study file.

    Raises
    ------
    StudyError
        One line: the file, the key, what is wrong.
    """
    path = Path(path)
    reader = _Reader(path)
    try:
        text = path.read_text(encoding=ENCODING)
    except (OSError, UnicodeDecodeError) as error:
        raise StudyError(f"{path}: cannot be read: {error}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise StudyError(f"{path}: not valid TOML: {error}") from None

    for section in data:
        if section not in _KEYS:
            raise reader.fail(section, f"unknown table (known: {', '.join(_KEYS)})")
        if not isinstance(data[section], dict):
            raise reader.fail(section, "must be a table")
        for key in data[section]:
            if key not in _KEYS[section]:
                raise reader.fail(f"{section}.{key}", f"unknown key (known: {', '.join(sorted(_KEYS[section]))})")
    for section, keys in _REQUIRED.items():
        for key in keys:
            if key not in data.get(section, {}):
                raise reader.fail(f"{section}.{key}", "missing")

    head = data["study"]
    name = head["name"]
    if not isinstance(name, str) or not _NAME.match(name):
        raise reader.fail("study.name", f"must be 1-64 letters, digits, '-' or '_', got {name!r}")
    title = head.get("title", name)
    if not isinstance(title, str):
        raise reader.fail("study.title", f"must be text, got {title!r}")
    seed = reader.integer(head, "study", "seed")
    if seed < 0:
        raise reader.fail("study.seed", f"must not be negative, got {seed}")
    samples = reader.integer(head, "study", "samples")
    if not 1 <= samples <= MAX_SAMPLES:
        raise reader.fail("study.samples", f"must be between 1 and {MAX_SAMPLES:,}, got {samples}")

    drive_table = data["drive"]
    drive = _drive(reader, drive_table)
    modification = reader.number(drive_table, "drive", "profile_modification_mm", positive=False, default=0.0)
    if modification < 0:
        raise reader.fail("drive.profile_modification_mm", f"must not be negative, got {modification:g}")

    tol = data["tolerances"]
    profile_grades = reader.grades(tol, "tolerances", "profile_grades")
    bore_grades = reader.grades(tol, "tolerances", "bore_grades")
    for grade in profile_grades:
        try:
            zone = profile_zone(drive, grade)
        except ToleranceError as error:
            raise reader.fail("tolerances.profile_grades", str(error)) from None
        if modification + zone >= max_profile_error(drive):
            raise reader.fail(
                "tolerances.profile_grades",
                f"IT{grade} allows {zone * 1000:g} µm of profile error, not small against the eccentricity "
                f"{drive.eccentricity:g} mm (the model needs less than half of it)",
            )
    if drive.output is not None:
        for grade in bore_grades:
            try:
                zone = bore_zone(drive, grade)
            except ToleranceError as error:
                raise reader.fail("tolerances.bore_grades", str(error)) from None
            if zone >= drive.eccentricity / 2:
                raise reader.fail(
                    "tolerances.bore_grades",
                    f"IT{grade} allows {zone * 1000:g} µm of bore clearance, not small against the eccentricity "
                    f"{drive.eccentricity:g} mm (the model needs less than half of it)",
                )
    profile_distribution = _distribution(reader, tol, "distribution", "empirical_profile", path)
    bore_distribution = _distribution(reader, tol, "bore_distribution", "empirical_bore", path, tol.get("distribution"))
    share = reader.number(tol, "tolerances", "tooth_to_tooth", positive=False, default=1.0)
    if not 0.0 <= share <= 1.0:
        raise reader.fail("tolerances.tooth_to_tooth", f"must lie in [0, 1], got {share:g}")

    sampling = tol.get("sampling", "random")
    if sampling not in SAMPLING_METHODS:
        raise reader.fail("tolerances.sampling", f"must be one of {', '.join(SAMPLING_METHODS)}, got {sampling!r}")
    problem = samples_problem(sampling, samples)
    if problem:
        raise reader.fail("study.samples", problem)

    lim = data.get("limits", {})
    fluctuation = reader.number(lim, "limits", "fluctuation_percent", default=1.0)
    lost_motion = reader.number(lim, "limits", "lost_motion_arcmin")
    if lost_motion is not None and drive.output is None:
        raise reader.fail("limits.lost_motion_arcmin", "needs the output mechanism in [drive] (output_pins, ...)")
    if lost_motion is None and drive.output is not None:
        lost_motion = 3.0
    target = reader.number(lim, "limits", "target_yield", default=0.95)
    confidence = reader.number(lim, "limits", "confidence", default=0.95)
    for key, value in (("target_yield", target), ("confidence", confidence)):
        if not 0.0 < value < 1.0:
            raise reader.fail(f"limits.{key}", f"must lie strictly between 0 and 1, got {value:g}")

    cost = data.get("cost", {})
    profile_cost = _costs(reader, cost, "profile", profile_grades)
    bore_cost = _costs(reader, cost, "bore", bore_grades)
    return Study(
        path=path, text=text, name=name, title=title, seed=seed, samples=samples, drive=drive,
        profile_modification=modification, profile_grades=profile_grades, bore_grades=bore_grades,
        profile_distribution=profile_distribution, bore_distribution=bore_distribution, tooth_to_tooth=share,
        limits=Limits(fluctuation, lost_motion, target, confidence), profile_cost=profile_cost, bore_cost=bore_cost,
        sampling=sampling,
    )  # fmt: skip


_GEOMETRY_KEY = {
    "z1": "z1", "module_mm": "module_mm", "addendum_factor": "addendum_factor", "pin_factor": "pin_factor",
    "pin_circle_radius": "pin_circle_radius_mm", "eccentricity": "eccentricity_mm", "pin_radius": "pin_radius_mm",
    "output_pins": "output_pins", "output_pin_diameter": "output_pin_diameter_mm",
    "bolt_circle_diameter": "bolt_circle_diameter_mm", "bore_diameter": "bore_diameter_mm",
}  # fmt: skip
_MODULE_FORM = ("module_mm", "addendum_factor", "pin_factor")
_DIRECT_FORM = ("pin_circle_radius_mm", "eccentricity_mm", "pin_radius_mm")
_MECHANISM = ("output_pins", "output_pin_diameter_mm", "bolt_circle_diameter_mm", "bore_diameter_mm")


def _drive(reader: _Reader, table: dict) -> Drive:
    z1 = reader.integer(table, "drive", "z1")
    module_given = [k for k in _MODULE_FORM if k in table]
    direct_given = [k for k in _DIRECT_FORM if k in table]
    if module_given and direct_given:
        raise reader.fail(f"drive.{direct_given[0]}", "give either the module form or the direct form, not both")
    form = _DIRECT_FORM if direct_given else _MODULE_FORM
    for key in form:
        if key not in table:
            raise reader.fail(f"drive.{key}", "missing")
    values = {key: reader.number(table, "drive", key) for key in form if key != "addendum_factor"}
    if "addendum_factor" in form:
        values["addendum_factor"] = reader.number(table, "drive", "addendum_factor", positive=False)
    mechanism = [k for k in _MECHANISM if k in table]
    output = None
    try:
        if mechanism:
            for key in _MECHANISM:
                if key not in table:
                    raise reader.fail(f"drive.{key}", "missing (the output mechanism needs all four keys)")
            output = OutputMechanism(
                reader.integer(table, "drive", "output_pins"),
                reader.number(table, "drive", "output_pin_diameter_mm"),
                reader.number(table, "drive", "bolt_circle_diameter_mm"),
                reader.number(table, "drive", "bore_diameter_mm"),
            )
        if form == _MODULE_FORM:
            return Drive.from_module(z1, values["module_mm"], values["addendum_factor"], values["pin_factor"], output)
        return Drive(z1, values["pin_circle_radius_mm"], values["eccentricity_mm"], values["pin_radius_mm"], output)
    except GeometryError as error:
        key = _GEOMETRY_KEY.get(error.field, error.field)
        if form == _MODULE_FORM:
            key = {"pin_circle_radius": "module_mm", "eccentricity": "addendum_factor", "pin_radius": "pin_factor"}.get(
                error.field, key
            )
        raise reader.fail(f"drive.{key}", error.message) from None


def _distribution(
    reader: _Reader, table: dict, key: str, empirical_key: str, path: Path, fallback=None
) -> Distribution:
    kind = table.get(key, fallback if fallback is not None else "uniform")
    if not isinstance(kind, str):
        raise reader.fail(f"tolerances.{key}", f"must be text, got {kind!r}")
    cp = reader.number(table, "tolerances", "cp", default=1.0)
    cpk = reader.number(table, "tolerances", "cpk")
    fractions: tuple[float, ...] = ()
    if kind == "empirical":
        source = table.get(empirical_key)
        if not isinstance(source, str):
            raise reader.fail(f"tolerances.{empirical_key}", "must name a CSV of measured fractions")
        try:
            fractions = read_fractions(path.parent / source)
        except (OSError, ValueError) as error:
            raise reader.fail(f"tolerances.{empirical_key}", str(error)) from None
    try:
        return Distribution(kind, cp, cpk, fractions)
    except ValueError as error:
        raise reader.fail(f"tolerances.{key}", str(error)) from None


def _costs(reader: _Reader, table: dict, key: str, grades: tuple[int, ...]) -> dict[int, float]:
    """The relative cost of every swept grade: the study's table, which must then cover
    every grade it sweeps, or the default rule for all (:func:`default_cost`)."""
    given = table.get(key, {})
    if not isinstance(given, dict):
        raise reader.fail(f"cost.{key}", "must be a table of grade = cost, e.g. IT7 = 2.0")
    if not given:
        return {grade: default_cost(grade) for grade in grades}
    costs: dict[int, float] = {}
    for name, value in given.items():
        try:
            grade = int(grade_name(name)[2:])
        except (ToleranceError, ValueError):
            raise reader.fail(f"cost.{key}.{name}", "is not an IT grade") from None
        if grade in costs:
            raise reader.fail(f"cost.{key}.{name}", f"names IT{grade} a second time")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise reader.fail(f"cost.{key}.{name}", f"must be a positive number, got {value!r}")
        if not 0 < value <= MAX_COST:
            raise reader.fail(
                f"cost.{key}.{name}", f"must be a relative cost above 0 and at most {MAX_COST:g}, got {value!r}"
            )
        costs[grade] = float(value)
    missing = [f"IT{g}" for g in grades if g not in costs]
    if missing:
        raise reader.fail(
            f"cost.{key}",
            f"gives no cost for {', '.join(missing)} (swept in tolerances.{key}_grades): give every swept grade "
            "a cost, or leave the table out for the default rule",
        )
    return {grade: costs[grade] for grade in grades}
