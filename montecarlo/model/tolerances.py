"""ISO 286-1 standard tolerances and the tolerance zones of docs/model.md §6.1.

The values live in ``montecarlo/model/data/iso286_it.csv`` (ISO 286-1:2010 Table 1 for IT1
to IT18 up to 3150 mm; Table 5 for IT01 and IT0, which the standard gives up to
500 mm only). Sizes are banded "over a up to and including b".
"""

from __future__ import annotations

import csv
import re
from functools import cache
from importlib import resources

from ..errors import InputError
from .geometry import Drive

GRADES = ("01", "0", *(str(g) for g in range(1, 19)))
"""Every ISO 286-1 standard tolerance grade, finest first, as written after ``IT``."""

_GRADE_PATTERN = re.compile(r"^(?:IT)?(01|0|[1-9]|1[0-8])$", re.IGNORECASE)


class ToleranceError(InputError):
    """A grade or size outside ISO 286-1."""


def grade_name(grade: int | str) -> str:
    """Normalise a grade (``7``, ``"7"``, ``"IT7"``, ``"01"``) to its table name ``"IT7"``.

    Raises
    ------
    ToleranceError
        If the grade is not one of IT01, IT0, IT1 ... IT18.
    """
    if isinstance(grade, bool):
        raise ToleranceError(f"IT grade must be one of IT01, IT0, IT1 ... IT18, got {grade!r}")
    text = str(grade).strip()
    match = _GRADE_PATTERN.match(text)
    if match is None:
        raise ToleranceError(f"IT grade must be one of IT01, IT0, IT1 ... IT18, got {grade!r}")
    return "IT" + match.group(1)


@cache
def _table() -> dict[str, list[tuple[float, float, float]]]:
    table: dict[str, list[tuple[float, float, float]]] = {}
    with resources.files("montecarlo.model.data").joinpath("iso286_it.csv").open(encoding="utf-8") as f:
        rows = csv.DictReader(line for line in f if not line.startswith("#"))
        for row in rows:
            table.setdefault(row["grade"], []).append(
                (float(row["size_over_mm"]), float(row["size_to_mm"]), float(row["tolerance_um"]))
            )
    return table


def standard_tolerance(grade: int | str, size: float) -> float:
    """ISO 286-1 standard tolerance ``IT(grade, size)`` [mm].

    Parameters
    ----------
    grade : int or str
        Grade, e.g. ``7``, ``"IT7"`` or ``"01"``.
    size : float
        Nominal size [mm], ``0 < size <= 3150`` (``<= 500`` for IT01 and IT0).

    Returns
    -------
    float
        The tolerance [mm] of the band "over a up to and including b" holding ``size``.

    Raises
    ------
    ToleranceError
        Unknown grade, or a size outside the range the standard tabulates.
    """
    name = grade_name(grade)
    bands = _table()[name]
    size = float(size)
    if not size > 0:
        raise ToleranceError(f"nominal size must be positive, got {size!r} mm")
    for over, upto, tolerance_um in bands:
        if over < size <= upto:
            return tolerance_um / 1000.0
    raise ToleranceError(
        f"nominal size {size:g} mm is beyond ISO 286-1 for {name} (tabulated up to {bands[-1][1]:g} mm)"
    )


def profile_zone(drive: Drive, grade: int | str) -> float:
    """Largest profile error of a grade, ``δ_max = IT(G, m·z1)/2`` [mm] (docs/model.md §6.1)."""
    return standard_tolerance(grade, drive.pitch_diameter) / 2


def bore_zone(drive: Drive, grade: int | str) -> float:
    """Largest radial bore clearance error of a grade, ``Δd_max = IT(G, d_p)/2`` [mm] (docs/model.md §6.1)."""
    if drive.output is None:
        raise ToleranceError("the drive has no output mechanism, so its bores have no tolerance zone")
    return standard_tolerance(grade, drive.output.bore_diameter) / 2
