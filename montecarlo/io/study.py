"""Study files (TOML): what to sample, against which limits, at what cost.

A study is data, never code: it is parsed with :mod:`tomllib` and every key is
checked. Any problem raises :class:`StudyError` with one line naming the file, the key
and what is wrong. Tables and keys::

    [study]       name, title, seed, samples (per grade combination)
    [drive]       z1, module_mm, addendum_factor, pin_factor (or pin_circle_radius_mm,
                  eccentricity_mm, pin_radius_mm); output_pins, output_pin_diameter_mm,
                  bolt_circle_diameter_mm, bore_diameter_mm; profile_modification_mm
    [tolerances]  profile_grades, bore_grades, distribution, cp, cpk, tooth_to_tooth,
                  bore_distribution, empirical_profile, empirical_bore; bore_fit ("H{grade}",
                  or a grade: "H7"), output_pin_fit ("g6"), ring_pin_fit ("h5"),
                  pin_distribution (ISO 286 classes, docs/model.md §2.3); profile_zone
                  ("removed": [0, δ_max] beyond the designed profile, the paper's; or
                  "centred" on it: material added or removed, ±δ_max/2); the parts' places
                  (docs/model.md §6.7): pin_position_mm, pin_circle_fit,
                  eccentricity_tolerance_mm, bore_position_mm, output_pin_position_mm,
                  bolt_circle_fit, place_distribution; each feature's own
                  <feature>_distribution; swept beside the profile and the bores (§6.8):
                  ring_pin_grades, output_pin_grades, pin_position_grades,
                  bore_position_grades, eccentricity_grades, pin_circle_grades,
                  output_pin_position_grades, bolt_circle_grades
    [load]        rated_torque_nm, face_width_mm, test_torque_nm, contact_law,
                  contact_stiffness_n_per_mm, youngs_modulus_mpa, poisson_ratio (optional:
                  the loaded drive, docs/model.md §8)
    [limits]      fluctuation_percent, lost_motion_arcmin, target_yield, confidence;
                  with a [load]: loaded_lost_motion_arcmin, loaded_te_pp_arcsec (largest
                  values), torsional_stiffness_nm_per_arcmin (the least)
    [cost]        profile, bore and each swept feature (grade -> relative cost)
"""

from __future__ import annotations

import csv
import math
import re
import tomllib
from collections.abc import Sequence
from pathlib import Path

from ..errors import StudyError
from ..mc.sampling import BLOCK, SAMPLING_METHODS, Distribution
from ..mc.study import FITTED, MAX_COST, MAX_SAMPLES, PINS, PLACED, SWEPT, Limits, Study, default_cost, samples_problem
from ..model.fits import limit_deviations, parse_class
from ..model.geometry import Drive
from ..model.kinematics import max_profile_error
from ..model.loaded import LoadError, check_load
from ..model.tolerances import ToleranceError, bore_zone, grade_name, profile_zone
from .drive_keys import LOAD_KEYS, read_drive, read_load
from .text import ENCODING, decimal

_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")

PLACE_KEYS = ("pin_position_mm", "pin_circle_fit", "eccentricity_tolerance_mm", "bore_position_mm",
              "output_pin_position_mm", "bolt_circle_fit", "place_distribution")  # fmt: skip
"""The parts' places of ``[tolerances]`` (docs/model.md §6.7)."""
KEYS = {
    "study": {"name", "title", "seed", "samples", "until_decided", "max_samples"},
    "drive": {
        "z1", "module_mm", "addendum_factor", "pin_factor", "pin_circle_radius_mm", "eccentricity_mm",
        "pin_radius_mm", "output_pins", "output_pin_diameter_mm", "bolt_circle_diameter_mm", "bore_diameter_mm",
        "profile_modification_mm",
    },
    "tolerances": {
        "profile_grades", "bore_grades", "distribution", "cp", "cpk", "tooth_to_tooth", "bore_distribution",
        "empirical_profile", "empirical_bore", "sampling", "bore_fit", "output_pin_fit", "ring_pin_fit",
        "pin_distribution", "profile_zone", *PLACE_KEYS, *(f"{name}_grades" for name in SWEPT),
        *(f"{name}_distribution" for name in SWEPT),
    },
    "load": set(LOAD_KEYS),
    "limits": {
        "fluctuation_percent", "lost_motion_arcmin", "target_yield", "confidence", "loaded_lost_motion_arcmin",
        "torsional_stiffness_nm_per_arcmin", "loaded_te_pp_arcsec",
    },
    "cost": {"profile", "bore", *SWEPT},
}  # fmt: skip
LOADED_LIMITS = ("loaded_lost_motion_arcmin", "torsional_stiffness_nm_per_arcmin", "loaded_te_pp_arcsec")
_REQUIRED = {"study": ("name", "seed", "samples"), "drive": ("z1",), "tolerances": ("profile_grades",)}


class _Reader:
    def __init__(self, path: Path, overridden: dict[str, str] | None = None):
        self.path = path
        self.overridden = overridden or {}

    def fail(self, key: str, message: str) -> StudyError:
        parts = key.split(".")
        given = next((".".join(parts[:n]) for n in range(len(parts), 1, -1) if ".".join(parts[:n]) in self.overridden),
                     None)  # fmt: skip
        if given is not None:  # a value from the command line (or a field of it): name the option that gave it
            error = StudyError(f"{self.overridden[given]}: {key}: {message} ({self.path})" if given != key
                               else f"{self.overridden[key]}: {message} ({self.path})")  # fmt: skip
        else:
            error = StudyError(f"{self.path}: {key}: {message}")
        error.key, error.message = key, message  # for a caller that names another key (a swept grade's)
        return error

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


def parse_override(text: str) -> tuple[str, str, object]:
    """``section.key=value`` (``montecarlo run --set``) as ``(section, key, value)``: the
    value is read as TOML (``3.5``, ``[7, 8]``, ``"normal"``), else as a plain decimal (``.9``),
    else taken as text (``normal``)."""
    if "=" not in text:
        raise StudyError(f"--set {text}: give section.key=value, e.g. limits.lost_motion_arcmin=3.5")
    name, _, raw = text.partition("=")
    section, dot, key = name.strip().partition(".")
    if not dot or section not in KEYS:
        raise StudyError(f"--set {text}: {name.strip()!r} is not section.key (sections: {', '.join(KEYS)})")
    if key not in KEYS[section]:
        raise StudyError(
            f"--set {text}: unknown key {key!r} in [{section}] (known: {', '.join(sorted(KEYS[section]))})"
        )
    try:
        value = tomllib.loads(f"value = {raw.strip()}")["value"]
    except tomllib.TOMLDecodeError:
        # '.9', which TOML does not take; a plain decimal only (float() takes '١٥' too, as 15)
        number = decimal(raw)
        value = number if number is not None else raw.strip()  # a bare word: text (distribution=normal)
    return section, key, value


def load_study(path: str | Path, overrides: Sequence[str] = (), samples: int | None = None) -> Study:
    """Read and validate a study file, with ``overrides`` (``section.key=value``, what-if
    values from ``montecarlo run --set``) in place of the file's values, each checked as
    the file's would be and recorded in the study's identity; ``samples`` (``--samples``)
    in place of the file's, checked with them.

    Raises
    ------
    StudyError
        One line: the file (or the ``--set`` option), the key, what is wrong.
    """
    path = Path(path)
    changes = [parse_override(text) for text in overrides]
    labels = {f"{section}.{key}": f"--set {text}" for (section, key, _), text in zip(changes, overrides, strict=True)}
    if samples is not None:
        changes.append(("study", "samples", samples))
        labels["study.samples"] = f"--samples {samples}"
    reader = _Reader(path, labels)
    try:
        text = path.read_text(encoding=ENCODING)
    except (OSError, UnicodeDecodeError) as error:
        raise StudyError(f"{path}: cannot be read: {error}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise StudyError(f"{path}: not valid TOML: {error}") from None
    for section, key, value in changes:
        if not isinstance(data.get(section, {}), dict):
            raise reader.fail(section, "must be a table")
        data.setdefault(section, {})[key] = value

    for section in data:
        if section not in KEYS:
            raise reader.fail(section, f"unknown table (known: {', '.join(KEYS)})")
        if not isinstance(data[section], dict):
            raise reader.fail(section, "must be a table")
        for key in data[section]:
            if key not in KEYS[section]:
                raise reader.fail(f"{section}.{key}", f"unknown key (known: {', '.join(sorted(KEYS[section]))})")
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
    if any(ord(c) < 32 and c not in "\t" for c in title):
        raise reader.fail("study.title", "must be one line of text, without control characters")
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
    placement = tol.get("profile_zone", "removed")
    if placement not in ("removed", "centred"):
        raise reader.fail(
            "tolerances.profile_zone",
            f'must be "removed" (material removed only, [0, δ_max]) or "centred" (added or removed, ±δ_max/2 '
            f"about the designed profile), got {placement!r}",
        )
    bore_letter, fixed_grade = _bore_fit(reader, tol)
    if "bore_grades" in tol:
        bore_grades = reader.grades(tol, "tolerances", "bore_grades")
        if fixed_grade is not None and bore_grades != (fixed_grade,):
            raise reader.fail(
                "tolerances.bore_fit",
                f"{tol['bore_fit']!r} fixes the bores at IT{fixed_grade}, but bore_grades sweeps "
                f'{", ".join(f"IT{g}" for g in bore_grades)}: write bore_fit = "{bore_letter}{{grade}}" to sweep',
            )
    elif fixed_grade is not None:
        bore_grades = (fixed_grade,)
    else:
        hint = ' (or give the bores\' class, bore_fit = "H7")' if drive.output is not None else ""
        raise reader.fail("tolerances.bore_grades", f"missing{hint}")
    for grade in profile_grades:
        try:
            zone = profile_zone(drive, grade)
        except ToleranceError as error:
            raise reader.fail("tolerances.profile_grades", str(error)) from None
        if modification + zone >= max_profile_error(drive):
            if modification > zone:  # the modification takes most of it
                raise reader.fail(
                    "drive.profile_modification_mm",
                    f"{modification:g} mm, with IT{grade}'s {zone * 1000:g} µm of profile error, is not small against "
                    f"the eccentricity {drive.eccentricity:g} mm (the model needs less than half of it)",
                )
            raise reader.fail(
                "tolerances.profile_grades",
                f"IT{grade} allows {zone * 1000:g} µm of profile error, not small against the eccentricity "
                f"{drive.eccentricity:g} mm (the model needs less than half of it)",
            )
    if drive.output is not None:
        grades_key = "tolerances.bore_grades" if "bore_grades" in tol else "tolerances.bore_fit"
        for grade in bore_grades:
            try:
                zone = bore_zone(drive, grade)
            except ToleranceError as error:
                raise reader.fail(grades_key, str(error)) from None
            if zone >= drive.eccentricity / 2:
                raise reader.fail(
                    grades_key,
                    f"IT{grade} allows {zone * 1000:g} µm of bore clearance, not small against the eccentricity "
                    f"{drive.eccentricity:g} mm (the model needs less than half of it)",
                )
    output_pin_fit = _pin_fit(reader, tol, "output_pin_fit")
    ring_pin_fit = _pin_fit(reader, tol, "ring_pin_fit")
    if output_pin_fit is not None and drive.output is None:
        raise reader.fail("tolerances.output_pin_fit", "needs the output mechanism in [drive] (output_pins, ...)")
    if "bore_fit" in tol and drive.output is None:
        raise reader.fail("tolerances.bore_fit", "needs the output mechanism in [drive] (output_pins, ...)")
    if "pin_distribution" in tol and output_pin_fit is None and ring_pin_fit is None:
        raise reader.fail("tolerances.pin_distribution", "needs a toleranced pin: ring_pin_fit or output_pin_fit")
    profile_distribution = _distribution(reader, tol, "distribution", "empirical_profile", path)
    bore_distribution = _distribution(reader, tol, "bore_distribution", "empirical_bore", path, tol.get("distribution"))
    share = reader.number(tol, "tolerances", "tooth_to_tooth", positive=False, default=1.0)
    if not 0.0 <= share <= 1.0:
        raise reader.fail("tolerances.tooth_to_tooth", f"must lie in [0, 1], got {share:g}")

    sampling = tol.get("sampling", "random")
    if sampling not in SAMPLING_METHODS:
        raise reader.fail("tolerances.sampling", f"must be one of {', '.join(SAMPLING_METHODS)}, got {sampling!r}")
    until_decided = head.get("until_decided", False)
    if not isinstance(until_decided, bool):
        raise reader.fail("study.until_decided", f"must be true or false, got {until_decided!r}")
    problem = samples_problem(sampling, samples, until_decided)
    if problem:
        raise reader.fail("study.samples", problem)
    max_samples = None
    if "max_samples" in head:
        max_samples = reader.integer(head, "study", "max_samples")
        if not until_decided:
            raise reader.fail("study.max_samples", "is the cap of an adaptive run: set until_decided = true")
        if not (samples <= max_samples <= MAX_SAMPLES and max_samples % BLOCK == 0):
            raise reader.fail(
                "study.max_samples",
                f"must be a multiple of {BLOCK} between samples ({samples:,}) and {MAX_SAMPLES:,}, got {max_samples:,}",
            )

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

    load = read_load(_DriveTable(reader, data["load"], "load")) if "load" in data else None
    if load is not None:
        try:
            check_load(drive, load)
        except LoadError as error:
            raise reader.fail(f"load.{error.field}", error.message) from None
    if "load" in data and load is None:
        raise reader.fail("load", "is empty: give rated_torque_nm and face_width_mm, or leave the table out")
    loaded_limits = {}
    for key in LOADED_LIMITS:
        value = reader.number(lim, "limits", key)
        if value is not None and load is None:
            raise reader.fail(f"limits.{key}", "is a loaded figure: it needs a [load] table (rated_torque_nm, ...)")
        loaded_limits[key] = value

    cost = data.get("cost", {})
    profile_cost = _costs(reader, cost, "profile", profile_grades)
    bore_cost = _costs(reader, cost, "bore", bore_grades)
    if "pin_distribution" in tol and tol["pin_distribution"] not in ("uniform", "normal", "worst"):
        raise reader.fail(
            "tolerances.pin_distribution",
            f"must be uniform, normal or worst (measured pins are not read yet), got {tol['pin_distribution']!r}",
        )
    common = tol.get("distribution")
    pin_distribution = _distribution(
        reader, tol, "pin_distribution", "", path, common if common != "empirical" else "uniform"
    )
    places = _places(reader, tol, drive, path, common)
    sweep, sweep_cost = _sweep(reader, tol, cost, drive)
    distributions = _feature_distributions(reader, tol)
    study = Study(
        path=path, text=text, name=name, title=title, seed=seed, samples=samples, drive=drive,
        profile_modification=modification, profile_grades=profile_grades, bore_grades=bore_grades,
        profile_distribution=profile_distribution, bore_distribution=bore_distribution, tooth_to_tooth=share,
        limits=Limits(fluctuation, lost_motion, target, confidence, **loaded_limits), profile_cost=profile_cost,
        bore_cost=bore_cost, load=load,
        sampling=sampling, overrides=tuple(overrides), until_decided=until_decided, max_samples=max_samples,
        bore_fit=bore_letter, output_pin_fit=output_pin_fit, ring_pin_fit=ring_pin_fit,
        pin_distribution=pin_distribution, profile_centred=placement == "centred", **places, sweep=sweep,
        sweep_cost=sweep_cost, distributions=distributions,
    )  # fmt: skip
    _check_distributions(reader, study)
    for grades in _extremes(study):  # each swept grade with the others at their coarsest
        fixed = study.at(grades) if grades else study
        if len(fixed.name) > 64:
            raise reader.fail("study.name", f"is too long for the sweep's run folders ({fixed.name!r}): shorten it")
        try:
            _check_fits(reader, fixed)
            _check_places(reader, fixed)
        except StudyError as error:
            if not grades:
                raise
            where = ", ".join(f"{name}_grades IT{grade}" for name, grade in grades.items())
            key = getattr(error, "key", None)
            if key is None:
                raise StudyError(f"{error} (with the swept {where})") from None
            for name, zone in (
                ("pin_position", "pin_position_mm"),
                ("eccentricity", "eccentricity_tolerance_mm"),
                ("bore_position", "bore_position_mm"),
                ("output_pin_position", "output_pin_position_mm"),
                ("pin_circle", "pin_circle_fit"),
                ("bolt_circle", "bolt_circle_fit"),
            ):  # a swept zone: name the key the file (or --set) gives
                if name in grades and key == f"tolerances.{zone}":
                    key = f"tolerances.{name}_grades"
            raise reader.fail(key, f"{error.message} (with the swept {where})") from None
    return study


def _sweep(reader: _Reader, tol: dict, cost: dict, drive: Drive) -> tuple[tuple, dict]:
    """The features swept beside the profile and the bores (``<feature>_grades``,
    docs/model.md §6.8), in :data:`SWEPT`'s order, and their costs per grade."""
    sweep, costs = [], {}
    for name in SWEPT:
        key = f"{name}_grades"
        fit = tol.get(f"{name}_fit") if name in FITTED else None
        if key not in tol:
            if isinstance(fit, str) and "{grade}" in fit:
                raise reader.fail(f"tolerances.{name}_fit", f"{fit!r} sweeps a grade: give tolerances.{key}")
            if name in cost:
                raise reader.fail(f"cost.{name}", f"prices a feature the study does not sweep: give tolerances.{key}")
            continue
        grades = reader.grades(tol, "tolerances", key)
        if name in FITTED and not (isinstance(fit, str) and fit.strip().endswith("{grade}")):
            example = {"ring_pin": "h{grade}", "output_pin": "g{grade}"}.get(name, "js{grade}")
            raise reader.fail(f"tolerances.{key}", f'needs tolerances.{name}_fit with a letter and "{{grade}}", e.g. '
                                                   f'"{example}"')  # fmt: skip
        fixed = f"{PLACED[name]}_mm" if name in PLACED else None  # the zone's own key
        if fixed in tol:
            raise reader.fail(f"tolerances.{key}", f"and tolerances.{fixed} both give the zone: give one")
        if name in ("output_pin", "bore_position", "output_pin_position", "bolt_circle") and drive.output is None:
            raise reader.fail(f"tolerances.{key}", "needs the output mechanism in [drive] (output_pins, ...)")
        sweep.append((name, grades))
        costs[name] = _costs(reader, cost, name, grades)
    return tuple(sweep), costs


def _feature_distributions(reader: _Reader, tol: dict) -> dict[str, Distribution]:
    """Each feature's own distribution (``<feature>_distribution``, a :data:`SWEPT` name):
    ``"normal"`` (with the study's ``cp``) or a table ``{ kind = "normal", cp = 1.67 }``; a
    pin's may also be ``worst`` and take a ``cpk``, a place's is centred (no worst end)."""
    out = {}
    for feature in SWEPT:
        key = f"tolerances.{feature}_distribution"
        if f"{feature}_distribution" not in tol:
            continue
        value = tol[f"{feature}_distribution"]
        pin = feature in PINS
        allowed = {"kind", "cp", "cpk"} if pin else {"kind", "cp"}
        table = isinstance(value, dict)
        if isinstance(value, str):
            value = {"kind": value}
        if not isinstance(value, dict):
            raise reader.fail(key, f'must be text or a table such as {{ kind = "normal", cp = 1.33 }}, got {value!r}')
        unknown = sorted(set(value) - allowed)
        if unknown:
            raise reader.fail(f"{key}.{unknown[0]}", f"is not a key here; use {', '.join(sorted(allowed))}")
        kinds = ("uniform", "normal", "worst") if pin else ("uniform", "normal")
        kind = value.get("kind")
        if kind is None:
            raise reader.fail(f"{key}.kind", f"is missing: {', '.join(kinds)}")
        if kind not in kinds:
            raise reader.fail(f"{key}.kind" if table else key, f"must be {', '.join(kinds)}, got {kind!r}")
        for name in ("cp", "cpk"):
            if name in value and kind != "normal":
                raise reader.fail(f"{key}.{name}", f'is for kind = "normal" only, not {kind!r}')
        # A pin's "normal" takes the study's cp and cpk, as pin_distribution does; a place's is centred.
        cp = reader.number(value, key, "cp") if "cp" in value else reader.number(tol, "tolerances", "cp", default=1.0)
        cpk = reader.number(value, key, "cpk") if "cpk" in value else None
        if pin and not table:
            cpk = reader.number(tol, "tolerances", "cpk")
        try:
            out[feature] = Distribution(kind, cp, cpk)
        except ValueError as error:
            raise _spread_error(reader, error, key, value) from None
    return out


def _check_distributions(reader: _Reader, study: Study) -> None:
    """A feature's own distribution needs the feature toleranced (or swept)."""
    for feature in study.distributions:
        if feature not in study.features:
            raise reader.fail(f"tolerances.{feature}_distribution",
                              f"spreads a feature the study does not tolerance: give the {SWEPT[feature][0]}'s "
                              f"zone or fit, or tolerances.{feature}_grades")  # fmt: skip


def _distinct(larger: float, smaller: float) -> tuple[str, str]:
    """Two numbers printed with as few significant digits as tell them apart (6 at least, as ``:g``)."""
    for digits in range(6, 16):
        a, b = f"{larger:.{digits}g}", f"{smaller:.{digits}g}"
        if a != b:
            return a, b
    return f"{larger:g}", f"{smaller:g}"


def _at_least(value: float, than: float) -> str:
    """``value`` (above ``than``) rounded up with as few decimals as keep it within a part of
    its excess over ``than`` (a hundredth): the least that makes room, in digits a planner can read."""
    for decimals in range(3, 13):
        scale = 10.0**decimals
        up = math.ceil(value * scale - 1e-6) / scale
        if up - value <= 0.01 * (value - than):
            return f"{up:.{decimals}f}".rstrip("0").rstrip(".")
    return f"{value:.12g}"


def _extremes(study: Study) -> list[dict[str, int]]:
    """Each swept grade of each swept feature, the other swept features at their coarsest
    (where the room runs out first): the combinations a study's checks try."""
    coarsest = {name: max(grades) for name, grades in study.sweep}
    if not coarsest:
        return [{}]
    return [{**coarsest, name: grade} for name, grades in study.sweep for grade in grades]


def _places(reader: _Reader, tol: dict, drive: Drive, path: Path, common: object) -> dict:
    """The parts' places of ``[tolerances]`` (:data:`PLACE_KEYS`) as :class:`Study` fields."""
    given = [key for key in (*PLACE_KEYS, *(f"{name}_grades" for name in PLACED), "pin_circle_grades",
                             "bolt_circle_grades") if key in tol]  # fmt: skip
    for key in ("bore_position_mm", "output_pin_position_mm", "bolt_circle_fit"):
        if key in tol and drive.output is None:
            raise reader.fail(f"tolerances.{key}", "needs the output mechanism in [drive] (output_pins, ...)")
    if given == ["place_distribution"]:
        raise reader.fail("tolerances.place_distribution", "needs a toleranced place: pin_position_mm, ...")
    places: dict = {}
    fields = {"pin_position_mm": "pin_position", "eccentricity_tolerance_mm": "eccentricity_tolerance",
              "bore_position_mm": "bore_position", "output_pin_position_mm": "output_pin_position"}  # fmt: skip
    for key, field in fields.items():
        value = reader.number(tol, "tolerances", key, positive=False)
        if value is not None and value < 0:
            raise reader.fail(f"tolerances.{key}", f"must not be negative, got {value:g}")
        if value is not None:
            places[field] = value
    for key in ("pin_circle_fit", "bolt_circle_fit"):
        if key in tol:
            text = tol[key]
            if isinstance(text, str) and text.strip().endswith("{grade}"):  # swept: <circle>_grades gives the grades
                letter = text.strip()[: -len("{grade}")]
                try:
                    parse_class(letter + "7")
                except ToleranceError as error:
                    raise reader.fail(f"tolerances.{key}", str(error).replace(repr(letter + "7"), repr(text))) from None
                places[key] = f"{letter}{{grade}}"
                continue
            try:
                tc = parse_class(text)
            except ToleranceError as error:
                raise reader.fail(f"tolerances.{key}", str(error)) from None
            if tc.grade in ("01", "0"):
                raise reader.fail(f"tolerances.{key}", f"IT{tc.grade} is not supported here; use IT1 to IT18")
            places[key] = str(tc)
    if "place_distribution" in tol or given:
        kind = tol.get("place_distribution", common if common in ("uniform", "normal") else "uniform")
        if kind not in ("uniform", "normal"):
            raise reader.fail(
                "tolerances.place_distribution",
                f"must be uniform or normal (a place has no one worst end, and measured places are not read yet), "
                f"got {kind!r}",
            )
        # Centred: a place has no cautious side for cpk to lean to.
        spread = _distribution(reader, {**tol, "place_distribution": kind}, "place_distribution", "", path)
        places["place_distribution"] = Distribution(spread.kind, spread.cp)
    return places


def _check_places(reader: _Reader, study: Study) -> None:
    """The parts' places against what the drive leaves room for: nothing large against the
    eccentricity, no ring pin standing into a disc, no output pin jammed in its bore. A refusal
    names the part that takes most of the room."""
    if not study.places_toleranced:
        return
    drive = study.drive
    for fit, diameter, name in ((study.pin_circle_fit, 2 * drive.pin_circle_radius, "pin_circle_fit"),
                                (study.bolt_circle_fit, drive.output.bolt_circle_diameter if drive.output else 0.0,
                                 "bolt_circle_fit")):  # fmt: skip
        if fit is None:
            continue
        try:
            limit_deviations(fit, diameter)
        except ToleranceError as error:
            raise reader.fail(f"tolerances.{name}", f"{error} (the circle's diameter, {diameter:g} mm)") from None
    ring = {"pin_position_mm": study.pin_position / 2, "pin_circle_fit": max(map(abs, study.pin_circle_range)),
            "eccentricity_tolerance_mm": study.eccentricity_tolerance}  # fmt: skip
    if study.profile_limit + study.place_limit >= max_profile_error(drive):
        reach = study.profile_limit + study.place_limit
        raise reader.fail(
            f"tolerances.{max(ring, key=ring.get)}", f"with the profile zone, a ring pin can meet {reach:g} mm of "
            f"offset, not small against the eccentricity {drive.eccentricity:g} mm (the model needs less than half "
            "of it)",
        )  # fmt: skip
    # A pin can come in by its own zone's radius, the pin circle's smallest and the eccentric
    # longer by its tolerance; the least offset a pin meets on a lobe must take that.
    inward = {**ring, "pin_circle_fit": max(-study.pin_circle_range[0], 0.0)}
    room = min(study.profile_floor(g) for g in study.profile_grades) + study.ring_pin_range[0]
    if sum(inward.values()) > room + 1e-12:
        need = study.profile_modification + sum(inward.values()) - room
        come, offset = _distinct(sum(inward.values()) * 1000, room * 1000)
        raise reader.fail(
            f"tolerances.{max(inward, key=inward.get)}",
            f"a ring pin can come {come} µm nearer the disc's centre (its position, the pin circle and the eccentric "
            f"together), more than the least profile offset, {offset} µm: it would stand into the disc; a designed "
            f"profile_modification_mm of at least {_at_least(need, study.profile_modification)} makes room",
        )
    if drive.output is None or (not study.bore_places and not study.eccentricity_tolerance):
        return
    least = drive.designed_bore_clearance + min(study.bore_offset(g) for g in study.bore_grades)
    least += study.output_pin_range[0]
    bores = {"bore_position_mm": study.bore_position / 2, "output_pin_position_mm": study.output_pin_position / 2,
             "bolt_circle_fit": max(map(abs, study.bolt_circle_range)),
             "eccentricity_tolerance_mm": study.eccentricity_tolerance}  # fmt: skip
    if study.bore_place_limit >= drive.eccentricity / 2:
        raise reader.fail(
            f"tolerances.{max(bores, key=bores.get)}",
            f"bores, output pins and the eccentric can sit {study.bore_place_limit:g} mm off their places in all, not "
            f"small against the eccentricity {drive.eccentricity:g} mm (the model needs less than half of it)",
        )
    if study.bore_place_limit > least + 1e-12:
        wider = drive.output.bore_diameter + 2 * (study.bore_place_limit - least)
        off, clearance = _distinct(study.bore_place_limit * 1000, least * 1000)
        raise reader.fail(
            f"tolerances.{max(bores, key=bores.get)}",
            f"bores, output pins and the eccentric can sit {off} µm off their places in all, more than the bores' "
            f"least radial clearance, {clearance} µm: a pin could jam in its bore; a bore_diameter_mm of at least "
            f"{_at_least(wider, drive.output.bore_diameter)} (or a looser fit, or tighter places) makes room",
        )


def _bore_fit(reader: _Reader, table: dict) -> tuple[str, int | None]:
    """``bore_fit``: a hole's fundamental-deviation letter with ``{grade}`` (swept by
    ``bore_grades``) or with a grade of its own; default ``"H{grade}"``."""
    text = table.get("bore_fit", "H{grade}")
    if not isinstance(text, str):
        raise reader.fail("tolerances.bore_fit", f'must be text such as "H{{grade}}" or "H7", got {text!r}')
    letter = text.strip()
    swept = letter.endswith("{grade}")
    if swept:
        letter = letter[: -len("{grade}")]
    try:
        tc = parse_class(letter + ("7" if swept else ""))
    except ToleranceError as error:  # quoting what the file says, not the class tried for it
        message = str(error).replace(repr(letter + "7"), repr(text)) if swept else str(error)
        raise reader.fail("tolerances.bore_fit", message) from None
    if tc.kind != "hole":
        raise reader.fail("tolerances.bore_fit", f"{text!r} is a shaft's class: a bore is a hole (upper case, 'H7')")
    if swept:
        return tc.letter, None
    if tc.grade in ("01", "0"):
        raise reader.fail("tolerances.bore_fit", f"IT{tc.grade} is not supported here; use IT1 to IT18")
    return tc.letter, int(tc.grade)


def _pin_fit(reader: _Reader, table: dict, key: str) -> str | None:
    """A pin's tolerance class (a shaft's: ``"g6"``, ``"h5"``), or None."""
    if key not in table:
        return None
    text = table[key]
    if isinstance(text, str) and text.strip().endswith("{grade}"):  # swept: <key>_grades gives the grades
        letter = text.strip()[: -len("{grade}")]
        try:
            tc = parse_class(letter + "7")
        except ToleranceError as error:
            raise reader.fail(f"tolerances.{key}", str(error).replace(repr(letter + "7"), repr(text))) from None
        if tc.kind != "shaft":
            raise reader.fail(f"tolerances.{key}", f"{text!r} is a hole's class: a pin is a shaft (lower case, 'g6')")
        return f"{tc.letter}{{grade}}"
    try:
        tc = parse_class(text)
    except ToleranceError as error:
        raise reader.fail(f"tolerances.{key}", str(error)) from None
    if tc.kind != "shaft":
        raise reader.fail(f"tolerances.{key}", f"{text!r} is a hole's class: a pin is a shaft (lower case, 'g6')")
    if tc.grade in ("01", "0"):
        raise reader.fail(f"tolerances.{key}", f"IT{tc.grade} is not supported here; use IT1 to IT18")
    return str(tc)


def _check_fits(reader: _Reader, study: Study) -> None:
    """The fits' zones against what the model can turn: no bore tighter than its pin
    beyond nominal, no ring pin standing into a disc cut to size, nothing large."""
    drive = study.drive
    if study.profile_centred:
        coarsest = max(study.profile_grades, key=lambda g: profile_zone(drive, g))
        if study.profile_floor(coarsest) < 0:
            half = profile_zone(drive, coarsest) / 2
            raise reader.fail(
                "tolerances.profile_zone",
                f"a centred IT{coarsest} zone adds up to {half * 1000:g} µm of material to the designed profile, which "
                f"would stand into the pins: set drive.profile_modification_mm to at least {half:g}",
            )
    try:
        ring_low, _ = study.ring_pin_range
    except ToleranceError as error:
        size = 2 * drive.pin_radius
        raise reader.fail("tolerances.ring_pin_fit", f"{error} (the ring pins' diameter, {size:g} mm)") from None
    floor = min(study.profile_floor(g) for g in study.profile_grades)
    if floor + ring_low < 0:
        need = study.profile_modification - floor - ring_low  # the modification that makes room
        raise reader.fail(
            "tolerances.ring_pin_fit",
            f"{study.ring_pin_fit} lets a ring pin be {-ring_low * 2000:g} µm over its diameter: it would stand into a "
            f"disc cut to size; a designed profile_modification_mm of at least "
            f"{_at_least(need, study.profile_modification)} makes room",
        )
    if study.profile_limit >= max_profile_error(drive):
        raise reader.fail(
            "tolerances.ring_pin_fit",
            f"with the profile zone it allows {study.profile_limit * 1000:g} µm, not small against the eccentricity "
            f"{drive.eccentricity:g} mm (the model needs less than half of it)",
        )
    if drive.output is None:
        return
    try:
        out_low, _ = study.output_pin_range
    except ToleranceError as error:
        raise reader.fail(
            "tolerances.output_pin_fit", f"{error} (the output pins' diameter, {drive.output.output_pin_diameter:g} mm)"
        ) from None
    for grade in study.bore_grades:
        try:
            low = study.bore_offset(grade)
        except ToleranceError as error:
            size = drive.output.bore_diameter
            raise reader.fail("tolerances.bore_fit", f"{error} (the bores' diameter, {size:g} mm)") from None
        if drive.designed_bore_clearance + low + out_low < 0:
            pins = f" with {study.output_pin_fit} pins" if study.output_pin_fit else ""
            short = -(drive.designed_bore_clearance + low + out_low) * 2000
            raise reader.fail(
                "tolerances.bore_fit" if low < 0 else "tolerances.output_pin_fit",
                f"{study.bore_fit}{grade} bores{pins} can be {short:g} µm tighter than d_cs + 2e (with the designed "
                "clearance): such a pin cannot orbit in its bore; choose a looser fit",
            )
    if study.clearance_limit >= drive.eccentricity / 2:
        pins = study.output_pin_range[1]
        raise reader.fail(
            "tolerances.output_pin_fit" if pins >= study.clearance_limit / 2 else "tolerances.bore_fit",
            f"the bores' clearance can reach {study.clearance_limit * 1000:g} µm, not small against the eccentricity "
            f"{drive.eccentricity:g} mm (the model needs less than half of it)",
        )


def _drive(reader: _Reader, table: dict) -> Drive:
    return read_drive(_DriveTable(reader, table))


class _DriveTable:
    """The ``[drive]`` (or ``[load]``) table as a :class:`~montecarlo.io.drive_keys.DriveSource`."""

    def __init__(self, reader: _Reader, table: dict, section: str = "drive"):
        self.reader, self.table, self.section = reader, table, section

    def has(self, key: str) -> bool:
        return key in self.table

    def number(self, key: str, positive: bool = True) -> float:
        return self.reader.number(self.table, self.section, key, positive=positive)

    def whole(self, key: str) -> int:
        return self.reader.integer(self.table, self.section, key)

    def word(self, key: str) -> str:
        value = self.table[key]
        if not isinstance(value, str):
            raise self.fail(key, f"must be text, got {value!r}")
        return value

    def fail(self, key: str, message: str) -> StudyError:
        return self.reader.fail(f"{self.section}.{key}", message)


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
        raise _spread_error(reader, error, f"tolerances.{key}", {}) from None


def _spread_error(reader: _Reader, error: ValueError, key: str, table: dict) -> StudyError:
    """A distribution's refusal, naming the number it is about: ``cp`` or ``cpk`` of the
    feature's own table, or the study's ``tolerances.cp``/``cpk`` (else the distribution's key)."""
    text = str(error)
    field = next((name for name in ("cpk", "cp") if text.startswith(f"{name} ")), None)
    if field is None:
        return reader.fail(key, text)
    message = text[len(field) + 1 :]
    return reader.fail(f"{key}.{field}" if field in table else f"tolerances.{field}", message)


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


def read_fractions(path: str | Path) -> tuple[float, ...]:
    """Measured deviations for an ``empirical`` distribution: a CSV with a ``fraction`` column.

    Each value is a measured deviation divided by the tolerance zone it was made to
    (``0`` at the lower limit, ``1`` at the upper).
    """
    with Path(path).open(newline="", encoding=ENCODING) as f:
        reader = csv.DictReader(f)
        rows = [(reader.line_num, row) for row in reader]  # line numbers of the file, blank lines counted
    if not rows or "fraction" not in rows[0][1]:
        raise ValueError(f"{path}: needs a header with a 'fraction' column")
    values = []
    for line, row in rows:
        value = decimal(row["fraction"] or "")
        if value is None:
            raise ValueError(f"{path}:{line}: column fraction: {row['fraction']!r} is not a number")
        values.append(value)
        if not 0.0 <= values[-1] <= 1.0:
            raise ValueError(f"{path}:{line}: column fraction: {values[-1]:g} is outside [0, 1]")
    return tuple(values)
