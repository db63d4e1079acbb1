"""Reproduction of the seed paper's tables (Csobán 2022, Tables 9–13; docs/model.md §9).

Tables 9–12: x = 0.3, rc* = 1, the profile error of Tables 5–8 (``IT(G, m z1)/2``) on
every tooth, perfect pins and bores. Table 13: the drive of Table 1 (m = 3, x = 0.25,
rc* = 1, 8 output pins of 20 mm on an 80 mm circle, 22.25 mm bores), z1 = 43 and 50,
profile errors IT5–IT9 by bore clearances IT5–IT9 (``IT(G, d_p)/2``), Δφ in radians.

The published values this copy holds are the CSVs ``montecarlo/paper/data/csoban2022_*.csv``,
transcribed cell by cell from the paper; Tables 11, 12 and Table 13 for z1 = 50 are held
back from this copy, so their cells are computed and printed without a comparison.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..io.cases import evaluate, parse_case
from ..model.geometry import Drive, OutputMechanism
from ..model.tolerances import bore_zone, profile_zone

FLUCTUATION_TABLES = {9: 1.0, 10: 2.0, 11: 3.0, 12: 5.0}  # table number: module [mm]
TOOTH_COUNTS = (9, 25, 43, 53, 117)
GRADES = (5, 6, 7, 8, 9)
BACKLASH_TOOTH_COUNTS = (43, 50)
ADDENDUM_FACTOR = 0.3
TABLE1_OUTPUT = OutputMechanism(output_pins=8, output_pin_diameter=20.0, bolt_circle_diameter=80.0, bore_diameter=22.25)


def table1_drive(z1: int = 43) -> Drive:
    """The seed's Table 1 drive: m = 3, x = 0.25, rc* = 1, with its output mechanism."""
    return Drive.from_module(z1, 3.0, 0.25, 1.0, output=TABLE1_OUTPUT)


@dataclass(frozen=True)
class Cell:
    """One cell of a reproduced table."""

    table: int
    quantity: str  # "fluctuation_percent" or "dphi_rad"
    module_mm: float
    z1: int
    profile_grade: int
    bore_grade: int | None
    profile_error_mm: float
    bore_error_mm: float | None
    computed: float
    published: float | None

    @property
    def relative_error(self) -> float | None:
        """``computed/published − 1`` [-], or None where the paper's value is not here."""
        if self.published is None:
            return None
        return self.computed / self.published - 1


def _published() -> dict[tuple, float]:
    values: dict[tuple, float] = {}
    data = resources.files("montecarlo.paper.data")
    with data.joinpath("csoban2022_tables9_10_fluctuation.csv").open(encoding="utf-8") as f:
        for row in csv.DictReader(f):
            key = ("fluctuation_percent", float(row["module_mm"]), int(row["z1"]), float(row["profile_error_mm"]))
            values[key] = float(row["fluctuation_percent"])
    with data.joinpath("csoban2022_table13_z43_dphi.csv").open(encoding="utf-8") as f:
        for row in csv.DictReader(f):
            key = ("dphi_rad", int(row["z1"]), float(row["profile_error_mm"]), float(row["bore_error_mm"]))
            values[key] = float(row["dphi_rad"])
    return values


def paper_cases() -> list[tuple[tuple[int, str, float, int, int, int | None], dict[str, str]]]:
    """The 145 cells of Tables 9–13 as rows of ``montecarlo evaluate``.

    Returns ``(key, row)`` pairs, ``key = (table, quantity, module, z1, profile grade,
    bore grade)``, ``row`` with the columns of :mod:`montecarlo.io.cases`.
    """
    out = []
    for table, module in FLUCTUATION_TABLES.items():
        for z1 in TOOTH_COUNTS:
            if module == 5.0 and z1 == 117:  # Tables 8 and 12 leave this cell empty
                continue
            drive = Drive.from_module(z1, module, ADDENDUM_FACTOR, 1.0)
            for grade in GRADES:
                row = {
                    "z1": str(z1),
                    "module_mm": f"{module:g}",
                    "addendum_factor": f"{ADDENDUM_FACTOR:g}",
                    "pin_factor": "1",
                    "profile_error_mm": f"{profile_zone(drive, grade):.10g}",
                }
                out.append(((table, "fluctuation_percent", module, z1, grade, None), row))
    mechanism = {
        "output_pins": "8",
        "output_pin_diameter_mm": "20",
        "bolt_circle_diameter_mm": "80",
        "bore_diameter_mm": "22.25",
    }
    for z1 in BACKLASH_TOOTH_COUNTS:
        drive = table1_drive(z1)
        for profile_grade in GRADES:
            for bore_grade in GRADES:
                row = {
                    "z1": str(z1),
                    "module_mm": "3",
                    "addendum_factor": "0.25",
                    "pin_factor": "1",
                    "profile_error_mm": f"{profile_zone(drive, profile_grade):.10g}",
                    **mechanism,
                    "bore_error_mm": f"{bore_zone(drive, bore_grade):.10g}",
                }
                out.append(((13, "dphi_rad", 3.0, z1, profile_grade, bore_grade), row))
    return out


def reproduce(angles_per_pitch: int = 48) -> list[Cell]:
    """Compute every cell of Tables 9–13 (145 cells) and pair it with the printed value.

    The cells go through exactly the path of ``montecarlo evaluate``.
    """
    published = _published()
    keyed = paper_cases()
    cases = [parse_case(Path("<paper>"), line, row) for line, (_, row) in enumerate(keyed, start=2)]
    results = evaluate(cases, angles_per_pitch)
    cells = []
    for ((table, quantity, module, z1, pg, bg), _), case, result in zip(keyed, cases, results, strict=True):
        bore = case.bore_error if bg is not None else None
        key = (quantity, module, z1, case.profile_error) if bg is None else (quantity, z1, case.profile_error, bore)
        cells.append(
            Cell(table, quantity, module, z1, pg, bg, case.profile_error, bore, result[quantity], published.get(key))
        )
    return cells


COLUMNS = (
    "table",
    "quantity",
    "module_mm",
    "z1",
    "profile_grade",
    "bore_grade",
    "profile_error_mm",
    "bore_error_mm",
    "computed",
    "published",
    "relative_error_percent",
)


def cell_row(cell: Cell) -> dict[str, str]:
    """A CSV row for a cell (empty strings where there is no value)."""

    def text(value: object) -> str:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return ""
        return f"{value:.10g}" if isinstance(value, float) else str(value)

    error = cell.relative_error
    return {
        "table": text(cell.table),
        "quantity": cell.quantity,
        "module_mm": text(cell.module_mm),
        "z1": text(cell.z1),
        "profile_grade": f"IT{cell.profile_grade}",
        "bore_grade": "" if cell.bore_grade is None else f"IT{cell.bore_grade}",
        "profile_error_mm": text(cell.profile_error_mm),
        "bore_error_mm": text(cell.bore_error_mm),
        "computed": text(cell.computed),
        "published": text(cell.published),
        "relative_error_percent": "" if error is None else f"{100 * error:.4f}",
    }


def format_table(cells: list[Cell]) -> str:
    """Side-by-side text of computed and printed values, one line a cell, with a summary."""
    lines = [
        f"{'table':>5} {'m':>4} {'z1':>4} {'profile':>7} {'bore':>5} {'computed':>12} {'paper':>12} {'rel. err':>9}"
    ]
    for c in cells:
        bore = "" if c.bore_grade is None else f"IT{c.bore_grade}"
        paper = "held back" if c.published is None else f"{c.published:.6g}"
        error = "" if c.relative_error is None else f"{100 * c.relative_error:+.3f}%"
        lines.append(
            f"{c.table:>5} {c.module_mm:>4g} {c.z1:>4} {'IT' + str(c.profile_grade):>7} {bore:>5} "
            f"{c.computed:>12.6g} {paper:>12} {error:>9}"
        )
    for quantity, label in (("fluctuation_percent", "fluctuation [%]"), ("dphi_rad", "Δφ [rad]")):
        compared = [abs(c.relative_error) for c in cells if c.quantity == quantity and c.relative_error is not None]
        total = sum(1 for c in cells if c.quantity == quantity)
        if compared:
            lines.append(
                f"{label}: {total} cells, {len(compared)} compared with the paper, "
                f"largest relative error {100 * max(compared):.3f}%, median {100 * float(np.median(compared)):.3f}%"
            )
    return "\n".join(lines)


# The paper's printed surfaces (Csobán 2022, eqs. 3 and 4): Δφ = a·Δd + b·Δd·d [rad, mm].
PAPER_SURFACES = {43: {"a": 1.1437, "b": -7686e-4}, 50: {"a": 1.3273, "b": -8458e-4}}


def paper_surface(drive: Drive) -> dict[str, float] | None:
    """The printed eq. 3 or 4 when ``drive`` is the seed's Table 1 drive, else None."""

    for z1, coefficients in PAPER_SURFACES.items():
        if drive == table1_drive(z1):
            return dict(coefficients)
    return None


def reproduction_rows() -> list[dict]:
    """The seed's Tables 9–13 computed beside the printed values (``montecarlo reproduce``)."""

    return [cell_row(c) for c in reproduce()]
