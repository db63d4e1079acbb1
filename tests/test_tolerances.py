"""ISO 286-1 values and the tolerance zones of docs/model.md §6.1 against the seed's tables."""

import math

import pytest

from montecarlo.model.geometry import Drive
from montecarlo.model.tolerances import GRADES, ToleranceError, bore_zone, grade_name, profile_zone, standard_tolerance
from montecarlo.paper.reproduce import table1_drive

# Seed Tables 5–8: profile error [mm] by module, z1 (columns) and IT5..IT9 (rows).
TOOTH_COUNTS = (9, 25, 43, 53, 117)
TABLES_5_TO_8 = {
    1: [
        [0.003, 0.0045, 0.0055, 0.0065, 0.0075],
        [0.0045, 0.0065, 0.008, 0.0095, 0.011],
        [0.0075, 0.0105, 0.0125, 0.015, 0.0175],
        [0.011, 0.0165, 0.0195, 0.023, 0.027],
        [0.018, 0.026, 0.031, 0.037, 0.0435],
    ],
    2: [
        [0.004, 0.0055, 0.0075, 0.0075, 0.01],
        [0.0055, 0.008, 0.011, 0.011, 0.0145],
        [0.009, 0.0125, 0.0175, 0.0175, 0.023],
        [0.0135, 0.0195, 0.027, 0.027, 0.036],
        [0.0215, 0.031, 0.0435, 0.0435, 0.0575],
    ],
    3: [
        [0.0045, 0.0065, 0.009, 0.009, 0.0125],
        [0.0065, 0.0095, 0.0125, 0.0125, 0.018],
        [0.0105, 0.015, 0.02, 0.02, 0.0285],
        [0.0165, 0.023, 0.0315, 0.0315, 0.0445],
        [0.026, 0.037, 0.05, 0.05, 0.07],
    ],
    5: [  # Table 8 has no z1 = 117 column
        [0.0055, 0.009, 0.01, 0.0115, None],
        [0.008, 0.0125, 0.0145, 0.016, None],
        [0.0125, 0.02, 0.023, 0.026, None],
        [0.0195, 0.0315, 0.036, 0.0405, None],
        [0.031, 0.05, 0.0575, 0.065, None],
    ],
}
# Seed Table 2 (z1 = 43 and 50, m = 3): printed with its row labels reversed
# (docs/model.md §6.1); in grade order IT5..IT9 it reads:
TABLE_2 = [0.009, 0.0125, 0.02, 0.0315, 0.05]
# Seed Table 3: diameter error of the 22.25 mm bores, IT5..IT9 [mm].
TABLE_3 = [0.0045, 0.0065, 0.0105, 0.0165, 0.026]

CELLS_5_TO_8 = [
    (m, z1, grade, rows[grade - 5][col])
    for m, rows in TABLES_5_TO_8.items()
    for grade in range(5, 10)
    for col, z1 in enumerate(TOOTH_COUNTS)
    if rows[grade - 5][col] is not None
]


@pytest.mark.parametrize(("module", "z1", "grade", "published"), CELLS_5_TO_8)
def test_tables_5_to_8_profile_zone(module, z1, grade, published):
    drive = Drive.from_module(z1, module, 0.3, 1.0)
    # Exact: the zone is half a tabulated ISO value, both in whole 0.5 µm steps.
    assert profile_zone(drive, grade) == pytest.approx(published, abs=1e-12)


@pytest.mark.parametrize("z1", [43, 50])
@pytest.mark.parametrize(("grade", "published"), list(zip(range(5, 10), TABLE_2, strict=True)))
def test_table2_profile_zone(z1, grade, published):
    assert profile_zone(table1_drive(z1), grade) == pytest.approx(published, abs=1e-12)


@pytest.mark.parametrize(("grade", "published"), list(zip(range(5, 10), TABLE_3, strict=True)))
def test_table3_bore_zone(grade, published):
    assert bore_zone(table1_drive(43), grade) == pytest.approx(published, abs=1e-12)


def test_bands_are_over_a_up_to_and_including_b():
    assert standard_tolerance(7, 18) == pytest.approx(0.018)  # 10 < 18 <= 18
    assert standard_tolerance(7, 18.0001) == pytest.approx(0.021)  # 18 < size <= 30
    assert standard_tolerance(7, 0.5) == pytest.approx(0.010)
    assert standard_tolerance(18, 3150) == pytest.approx(33.0)


def test_every_grade_covers_its_range_and_grows_with_size_and_grade():
    for grade in GRADES:
        top = 500 if grade in ("01", "0") else 3150
        values = [standard_tolerance(grade, s) for s in (1, 5, 50, 400, top)]
        assert values == sorted(values)
        assert all(math.isfinite(v) and v > 0 for v in values)
    for size in (2, 40, 450):
        by_grade = [standard_tolerance(g, size) for g in GRADES]
        assert by_grade == sorted(by_grade)


@pytest.mark.parametrize(("grade", "size"), [("IT19", 10), ("ITx", 10), (7, 3150.1), (7, 0), (7, -1), ("01", 600)])
def test_out_of_standard_is_refused(grade, size):
    with pytest.raises(ToleranceError):
        standard_tolerance(grade, size)


def test_grade_names():
    assert grade_name(7) == grade_name("7") == grade_name("it7") == "IT7"
    assert grade_name("01") == "IT01"
    with pytest.raises(ToleranceError):
        grade_name(True)


def test_published_copy_matches_shared():
    # The package ships the seed's printed tables for `montecarlo reproduce`; they must be
    # the files of ../shared/data.
    from importlib import resources

    from conftest import SHARED_DATA

    if not SHARED_DATA.exists():
        pytest.skip("no shared/ beside this checkout")
    for path in SHARED_DATA.glob("csoban2022_*.csv"):
        packaged = resources.files("montecarlo.paper.data").joinpath(path.name).read_text(encoding="utf-8")
        assert packaged == path.read_text(encoding="utf-8"), path.name
