"""Case tables for ``montecarlo evaluate``: reading, validation, evaluation, writing.

One row is one drive with a uniform profile error and, optionally, an output
mechanism with a uniform bore clearance. Columns (units in the names):

- ``z1`` and either the module form ``module_mm, addendum_factor, pin_factor`` or the
  direct form ``pin_circle_radius_mm, eccentricity_mm, pin_radius_mm``;
- ``profile_error_mm``: inward offset of every lobe (negative: material added);
- optionally ``ring_pin_error_mm``: how much every ring pin's radius falls short of
  nominal (half its diameter's; negative: oversize), which the pins meet as that much
  more profile offset (docs/model.md §2.3); the two together must not be negative;
- optionally ``output_pins, output_pin_diameter_mm, bolt_circle_diameter_mm,
  bore_diameter_mm`` (all four or none), ``bore_error_mm`` (radial clearance of
  every bore beyond nominal, default 0) and ``output_pin_error_mm`` (how much every
  output pin's radius falls short, added to its bore's clearance; together not negative);
- optionally the parts' places (docs/model.md §2.4), each uniform over its parts:
  ``pin_circle_error_mm`` (the ring pins' circle's radius beyond nominal: every pin that
  much out), ``eccentricity_error_mm`` (the as-built eccentricity less the designed one),
  ``bore_circle_error_mm`` and ``bolt_circle_error_mm`` (the radius of the bores' circle on
  the disc and of the output pins' on the flange, beyond the bolt circle's);
- optionally the load (docs/model.md §8): ``rated_torque_nm`` and ``face_width_mm``,
  with ``test_torque_nm`` (default 3 % of rated), ``contact_law`` (``hertz`` or
  ``linear``), ``contact_stiffness_n_per_mm`` (linear only), ``youngs_modulus_mpa`` and
  ``poisson_ratio`` (steel by default). A table with load columns gets the loaded
  figures too (:data:`LOADED`), empty on rows without a torque.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.envelope import SolverError
from ..model.geometry import Drive
from ..model.kinematics import max_profile_error, solve
from ..model.loaded import FIGURES as LOADED
from ..model.loaded import Load, LoadError, solve_loaded
from ..model.places import AssemblyError, Placement
from .drive_keys import DRIVE_KEYS, LOAD_KEYS, MECHANISM, read_drive, read_load
from .files import atomic_write, output_path
from .text import ENCODING, decimal

PLACES = {  # column: Placement field
    "pin_circle_error_mm": "pin_radial", "eccentricity_error_mm": "eccentricity_error",
    "bore_circle_error_mm": "bore_radial", "bolt_circle_error_mm": "output_pin_radial",
}  # fmt: skip
PARTS = {  # the columns that can leave each side no room (places.AssemblyError.parts)
    "ring": ("pin_circle_error_mm", "eccentricity_error_mm"),
    "bores": ("eccentricity_error_mm", "bore_circle_error_mm", "bolt_circle_error_mm"),
}
KNOWN = (*DRIVE_KEYS, "profile_error_mm", "bore_error_mm", "ring_pin_error_mm", "output_pin_error_mm", *PLACES,
         *LOAD_KEYS)  # fmt: skip
RESULTS = ("fluctuation_percent", "te_pp_arcsec", "phi0_rad", "dphi_rad", "lost_motion_arcmin")


class CaseError(InputError):
    """A bad case file: the message names the file, the line and the column."""


@dataclass(frozen=True)
class Case:
    """One validated row."""

    line: int
    values: dict[str, str]
    drive: Drive
    profile_error: float  # with the ring pins' shortfall: the offset every pin meets (docs/model.md §2.3)
    bore_error: float  # with the output pins' shortfall: each bore's radial clearance beyond nominal
    load: Load | None = None
    places: tuple[tuple[str, float], ...] = ()  # (column, value) of the places given (PLACES)

    def placement(self) -> Placement | None:
        """The row's parts' places (:class:`~montecarlo.model.places.Placement`)."""
        return Placement.of(self.drive, 1, **{PLACES[column]: value for column, value in self.places})


def _number(path: Path, line: int, column: str, text: str) -> float:
    value = decimal(text)
    if value is None:  # float() would also take '3_0' (30), '١٢'
        word = text.strip().lower().lstrip("+-")
        kind = "a finite number" if word in ("nan", "inf", "infinity") else "a number"
        raise CaseError(f"{path}:{line}: column {column}: {text!r} is not {kind}")
    if not math.isfinite(value):  # an exponent past the range of a float
        raise CaseError(f"{path}:{line}: column {column}: {text!r} is not a finite number")
    return value


def _whole(path: Path, line: int, column: str, text: str) -> int:
    value = _number(path, line, column, text)
    if value != int(value):
        raise CaseError(f"{path}:{line}: column {column}: {text!r} is not a whole number")
    return int(value)


class _Row:
    """One row's cells as a :class:`~montecarlo.io.drive_keys.DriveSource`."""

    def __init__(self, path: Path, line: int, given: dict[str, str]):
        self.path, self.line, self.given = path, line, given

    def has(self, key: str) -> bool:
        return key in self.given

    def number(self, key: str, positive: bool = True) -> float:  # the drive checks its own signs
        return _number(self.path, self.line, key, self.given[key])

    def whole(self, key: str) -> int:
        if key not in self.given:
            raise self.fail(key, "missing value")
        return _whole(self.path, self.line, key, self.given[key])

    def word(self, key: str) -> str:
        return self.given[key]

    def fail(self, key: str, message: str) -> CaseError:
        return CaseError(f"{self.path}:{self.line}: column {key}: {message}")


def parse_case(path: Path, line: int, row: dict[str, str]) -> Case:
    """Validate one row into a :class:`Case`; raise :class:`CaseError` naming the column."""
    given = {k: v.strip() for k, v in row.items() if v is not None and v.strip() != ""}

    def need(column: str) -> str:
        if column not in given:
            raise CaseError(f"{path}:{line}: column {column}: missing value")
        return given[column]

    drive = read_drive(_Row(path, line, given))
    output = drive.output

    profile_error = _number(path, line, "profile_error_mm", need("profile_error_mm"))
    ring = _number(path, line, "ring_pin_error_mm", given["ring_pin_error_mm"]) if "ring_pin_error_mm" in given else 0.0
    if profile_error + ring < 0:
        column = "ring_pin_error_mm" if ring < 0 <= profile_error else "profile_error_mm"
        other = "profile_error_mm" if column == "ring_pin_error_mm" else "ring_pin_error_mm"
        raised = f"with {other} " if "ring_pin_error_mm" in given else ""
        raise CaseError(
            f"{path}:{line}: column {column}: {raised}must not be negative, got {profile_error + ring:g}: "
            "material added beyond what thinner ring pins make room for stands into the pins (the disc cannot be "
            "assembled)"
        )
    profile_error += ring
    if profile_error >= max_profile_error(drive):
        column = "ring_pin_error_mm" if ring > profile_error - ring else "profile_error_mm"
        raise CaseError(
            f"{path}:{line}: column {column}: {profile_error:g} mm is not small against the "
            f"eccentricity {drive.eccentricity:g} mm (the model needs less than half of it)"
        )
    parts = {}  # the bore's clearance error and its pin's shortfall
    for column in ("bore_error_mm", "output_pin_error_mm"):
        if column in given:
            if output is None:
                mechanism = ", ".join(MECHANISM)
                raise CaseError(f"{path}:{line}: column {column}: the row has no output mechanism ({mechanism})")
            parts[column] = _number(path, line, column, given[column])
    own, pin = parts.get("bore_error_mm", 0.0), parts.get("output_pin_error_mm", 0.0)
    bore_error = own + pin
    # A refusal names the larger of the two parts.
    column = "output_pin_error_mm" if "output_pin_error_mm" in given and abs(pin) > abs(own) else "bore_error_mm"
    if output is not None and bore_error + drive.designed_bore_clearance < 0:
        raise CaseError(
            f"{path}:{line}: column {column}: the bore's clearance with its pin's (and the designed "
            f"{drive.designed_bore_clearance:g} mm) must not be negative, got "
            f"{bore_error + drive.designed_bore_clearance:g}: a bore tighter than d_cs + 2e cannot let its pin orbit"
        )
    if output is not None and bore_error >= drive.eccentricity / 2:
        raise CaseError(
            f"{path}:{line}: column {column}: {bore_error:g} mm of bore clearance is not small against the "
            f"eccentricity {drive.eccentricity:g} mm (the model needs less than half of it)"
        )
    places = []
    for column, field in PLACES.items():
        if column not in given:
            continue
        if field not in ("pin_radial", "eccentricity_error") and output is None:
            raise CaseError(f"{path}:{line}: column {column}: the row has no output mechanism ({', '.join(MECHANISM)})")
        value = _number(path, line, column, given[column])
        if abs(value) >= drive.eccentricity / 2:
            raise CaseError(
                f"{path}:{line}: column {column}: {value:g} mm is not small against the eccentricity "
                f"{drive.eccentricity:g} mm (the model needs less than half of it)"
            )
        places.append((column, value))
    ring_side = [place for place in places if place[0] in PARTS["ring"]]
    if ring_side:  # the ring pins' and the eccentric's displacements count with the profile's
        column, value = max(ring_side, key=lambda place: abs(place[1]))
        if profile_error + abs(value) >= max_profile_error(drive):
            named = "profile_error_mm" if profile_error >= abs(value) else column
            raise CaseError(
                f"{path}:{line}: column {named}: the profile error {profile_error:g} mm with {column} {value:g} mm "
                f"is not small against the eccentricity {drive.eccentricity:g} mm (the model needs their sum below "
                "half of it)"
            )
    load = read_load(_Row(path, line, given))
    return Case(line, dict(row), drive, profile_error, bore_error, load, tuple(places))


def read_cases(path: str | os.PathLike[str]) -> tuple[list[str], list[Case]]:
    """Read and validate a case table; returns the header and the cases in file order.

    Raises
    ------
    CaseError
        One line naming the file, the line number and the column at fault.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding=ENCODING) as f:
            reader = csv.DictReader(f)
            header = list(reader.fieldnames or [])
            if not header:
                raise CaseError(f"{path}:1: the file is empty; it needs a header line with {', '.join(KNOWN[:1])}, ...")
            unknown = [c for c in header if c not in KNOWN]
            if unknown and len(header) == 1 and ";" in header[0]:
                raise CaseError(f"{path}:1: the header is one column with semicolons; separate the columns by commas")
            if unknown:
                raise CaseError(f"{path}:1: column {unknown[0]}: unknown column (known: {', '.join(KNOWN)})")
            twice = next((c for i, c in enumerate(header) if c in header[:i]), None)
            if twice is not None:
                raise CaseError(f"{path}:1: column {twice}: given twice")
            cases = []
            for row in reader:
                if None in row:
                    raise CaseError(f"{path}:{reader.line_num}: more cells than columns in the header")
                if any(value is None for value in row.values()):
                    missing = next(column for column, value in row.items() if value is None)
                    raise CaseError(
                        f"{path}:{reader.line_num}: column {missing}: fewer cells than columns in the header "
                        "(leave a cell empty with a comma)"
                    )
                cases.append(parse_case(path, reader.line_num, row))
    except (OSError, UnicodeDecodeError) as error:
        raise CaseError(f"{path}: cannot be read: {error}") from None
    if not cases:
        raise CaseError(f"{path}:2: the file has a header but no cases")
    return header, cases


def evaluate(cases: Sequence[Case], angles_per_pitch: int = 48, path: Path | None = None) -> list[dict[str, float]]:
    """Solve every case, grouped by drive (rows with the parts' places apart, each with
    its own) so each group is one vectorised solve; where a group cannot be solved, its rows
    alone, so that the refusal names the first row at fault in the file.

    Returns one dict of :data:`RESULTS` per case, in input order (NaN where a row has
    no output mechanism).
    """
    groups: dict[tuple[Drive, bool], list[int]] = {}
    for index, case in enumerate(cases):
        groups.setdefault((case.drive, bool(case.places)), []).append(index)
    results: list[dict[str, float]] = [{} for _ in cases]
    faults: list[tuple[int, CaseError]] = []  # (line, refusal): the first in the file is raised
    for (drive, placed), members in groups.items():
        try:
            solution = _solve_rows(drive, [cases[i] for i in members], angles_per_pitch)
        except (AssemblyError, SolverError):
            if not placed:
                raise
            for i in members:  # the first row at fault, in file order
                try:
                    _solve_rows(drive, [cases[i]], angles_per_pitch)
                except (AssemblyError, SolverError) as error:
                    faults.append((cases[i].line, _refusal(path, cases[i], error)))
                    break
            continue
        for position, index in enumerate(members):
            results[index] = {name: float(getattr(solution, name)[position]) for name in RESULTS}
    for index, case in enumerate(cases):
        if case.load is None or any(line <= case.line for line, _ in faults):
            continue
        bores = np.array([[case.bore_error] * case.drive.output.output_pins]) if case.drive.output else None
        profile = np.full((1, case.drive.z1), case.profile_error)
        try:  # the reference solver, one case at a time
            figures = solve_loaded(case.drive, profile, bores, case.load, placement=case.placement())
        except LoadError as error:
            where = f"{path or 'cases'}:{case.line}"
            faults.append((case.line, CaseError(f"{where}: column {error.field}: {error.message}")))
            continue
        except (AssemblyError, SolverError) as error:
            faults.append((case.line, _refusal(path, case, error)))
            continue
        results[index] |= {name: float(figures[name][0]) for name in LOADED}
    if faults:
        raise min(faults, key=lambda fault: fault[0])[1]
    return results


def _solve_rows(drive: Drive, rows: Sequence[Case], angles_per_pitch: int):
    """The exact solve of rows of one drive, each with its own places."""
    given = {column for row in rows for column, _ in row.places}
    values = {PLACES[column]: np.array([dict(row.places).get(column, 0.0) for row in rows]) for column in given}
    placement = Placement.of(drive, len(rows), **values)
    return solve(
        drive,
        np.array([row.profile_error for row in rows]),
        np.array([row.bore_error for row in rows]),
        placement=placement,
        angles_per_pitch=angles_per_pitch,
    )


def _refusal(path: Path | None, case: Case, error: Exception) -> CaseError:
    """A row's parts that stand into each other, or that the solver cannot solve, as one
    line naming the largest of the place columns that can cause it."""
    where = f"{path or 'cases'}:{case.line}"
    if not case.places:
        raise error
    if isinstance(error, AssemblyError):
        given = [place for place in case.places if place[0] in PARTS[error.parts]] or list(case.places)
        column = max(given, key=lambda place: abs(place[1]))[0]
        return CaseError(f"{where}: column {column}: {error}")
    column = max(case.places, key=lambda place: abs(place[1]))[0]
    return CaseError(
        f"{where}: column {column}: the exact solver could not solve this row ({error}); parts that touch along a "
        "whole valley (a displacement equal to the profile modification) do that: change it a little"
    )


def _format(value: float) -> str:
    return "" if math.isnan(value) else f"{value:.10g}"


def write_atomically(path: str | os.PathLike[str], header: Sequence[str], rows: Iterable[dict[str, str]]) -> None:
    """Write a CSV atomically (:func:`montecarlo.io.files.atomic_write`)."""

    def write(temporary: Path) -> None:
        with temporary.open("w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=list(header), lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)

    atomic_write(Path(path), write)


def evaluate_file(source: str | os.PathLike[str], target: str | os.PathLike[str], angles_per_pitch: int = 48) -> int:
    """``montecarlo evaluate``: read, solve and write; returns the number of cases."""
    target = output_path(target, [source])
    header, cases = read_cases(source)
    results = evaluate(cases, angles_per_pitch, Path(source))
    rows = (
        {**{c: case.values.get(c, "") for c in header}, **{k: _format(v) for k, v in result.items()}}
        for case, result in zip(cases, results, strict=True)
    )
    loaded = any(c in LOAD_KEYS for c in header)
    write_atomically(target, [*header, *RESULTS, *(LOADED if loaded else ())], rows)
    return len(cases)
