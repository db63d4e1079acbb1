"""Shared fixtures: the seed paper's printed tables.

The tables are read from ``../shared/data`` (transcribed cell by cell from Csobán 2022);
where a checkout has no ``shared/`` beside it, the package's own copy of the same files
is used (``test_published_copy_matches_shared`` checks the two agree).
"""

from __future__ import annotations

import csv
from importlib import resources
from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def published_table(name: str) -> list[dict[str, str]]:
    """Rows of one of the seed's published tables, as strings."""
    path = SHARED_DATA / name
    if path.exists():
        text = path.read_text(encoding="utf-8")
    else:
        text = resources.files("montecarlo.paper.data").joinpath(name).read_text(encoding="utf-8")
    return list(csv.DictReader(text.splitlines()))


def _fluctuation(table: int) -> list[tuple[float, int, int, float, float]]:
    rows = published_table("csoban2022_tables9_10_fluctuation.csv")
    return [
        (
            float(r["module_mm"]),
            int(r["z1"]),
            int(r["it_grade"]),
            float(r["profile_error_mm"]),
            float(r["fluctuation_percent"]),
        )
        for r in rows
        if int(r["table"]) == table
    ]


@pytest.fixture(scope="session")
def table9_fluctuation_m1():
    """Seed Table 9 (m = 1 mm): (module, z1, IT grade, profile error [mm], fluctuation [%])."""
    return _fluctuation(9)


@pytest.fixture(scope="session")
def table10_fluctuation_m2():
    """Seed Table 10 (m = 2 mm): (module, z1, IT grade, profile error [mm], fluctuation [%])."""
    return _fluctuation(10)


@pytest.fixture(scope="session")
def table13_dphi_z43():
    """Seed Table 13, z1 = 43: (profile error [mm], bore error [mm], Δφ [rad])."""
    rows = published_table("csoban2022_table13_z43_dphi.csv")
    return [(float(r["profile_error_mm"]), float(r["bore_error_mm"]), float(r["dphi_rad"])) for r in rows]
