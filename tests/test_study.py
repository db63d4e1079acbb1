"""Study files: a corpus of bad ones, each refused with one line, exit 2 and nothing written."""

import subprocess
import sys

import pytest

from montecarlo.cli import main
from montecarlo.io.study import load_study
from montecarlo.mc.study import default_cost
from studies import SMALL, write_study


def test_small_study_loads(tmp_path):
    study = load_study(write_study(tmp_path))
    assert study.name == "small" and study.drive.z1 == 25
    assert study.profile_grades == (6, 8) and study.bore_grades == (7,)
    assert study.cost(6, 7) == pytest.approx(default_cost(6) + default_cost(7))
    assert default_cost(9) == 1.0 and default_cost(7) == pytest.approx(2.0)


BAD = [
    ("samples = 600", "samples = 0", "study.samples"),
    ("samples = 600", "samples = 100000000000", "study.samples"),
    ("samples = 600", 'samples = "600"', "study.samples"),
    ("seed = 7", "seed = -1", "study.seed"),
    ('name = "small"', 'name = "../etc"', "study.name"),
    ('name = "small"', 'name = "a/b"', "study.name"),
    ('title = "Small test drive"', 'title = "x"\ncolour = "red"', "study.colour"),
    ("[limits]", "[limitz]", "limitz"),
    ("z1 = 25", "z1 = 25.5", "drive.z1"),
    ("module_mm = 2.0", "module_mm = -2.0", "drive.module_mm"),
    ("module_mm = 2.0", "module_mm = nan", "drive.module_mm"),
    ("module_mm = 2.0", "module_mm = 0.0", "drive.module_mm"),
    ("pin_factor = 1.0", "pin_factor = 1.9", "drive.pin_factor"),  # undercut
    ("bore_diameter_mm = 9.4", "bore_diameter_mm = 8.5", "drive.bore_diameter_mm"),
    ("bore_diameter_mm = 9.4", "", "drive.bore_diameter_mm"),
    ("profile_grades = [6, 8]", "profile_grades = [6, 19]", "tolerances.profile_grades"),
    ("profile_grades = [6, 8]", "profile_grades = []", "tolerances.profile_grades"),
    ("profile_grades = [6, 8]", 'profile_grades = ["IT6", "ITx"]', "tolerances.profile_grades"),
    ("bore_grades = [7]", "bore_grades = [17]", "tolerances.bore_grades"),  # IT17: half the bore is not small
    ('distribution = "uniform"', 'distribution = "gauss"', "tolerances.distribution"),
    ("tooth_to_tooth = 0.3", "tooth_to_tooth = 1.3", "tolerances.tooth_to_tooth"),
    ("target_yield = 0.5", "target_yield = 1.5", "limits.target_yield"),
    ("fluctuation_percent = 3.0", "fluctuation_percent = -3.0", "limits.fluctuation_percent"),
    ("lost_motion_arcmin = 4.0", "lost_motion_arcmin = inf", "limits.lost_motion_arcmin"),
    ("[study]", "[study\n", "not valid TOML"),
    ('distribution = "uniform"', 'distribution = "uniform"\nsampling = "halton"', "tolerances.sampling"),
    ('distribution = "uniform"', 'distribution = "uniform"\nsampling = "sobol"', "study.samples"),  # 600 < 2 blocks
    # A cost table covers every swept grade or none (issue 16): IT6 would get the default.
    ("confidence = 0.95", "confidence = 0.95\n[cost]\nprofile = { IT8 = 1.0 }", "cost.profile: gives no cost for IT6"),
    ("confidence = 0.95", "confidence = 0.95\n[cost]\nprofile = { IT6 = 1e308, IT8 = 1.0 }", "cost.profile.IT6"),
    ("confidence = 0.95", 'confidence = 0.95\n[cost]\nprofile = { IT6 = 3, "6" = 1, IT8 = 1 }', "second time"),
    # ISO 286 classes of the bores and the pins (docs/model.md §2.3).
    ("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\nbore_fit = "h{grade}"', "bore_fit: 'h{grade}' is a shaft"),
    ("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\nbore_fit = "H6"', "fixes the bores at IT6"),
    ("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\nbore_fit = "X{grade}"', "bore_fit: 'X{grade}' is not"),
    ("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\nbore_fit = "K{grade}"', "tighter than d_cs + 2e"),
    ("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\noutput_pin_fit = "G6"', "tolerances.output_pin_fit"),
    ("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\noutput_pin_fit = "m6"', "tighter than d_cs + 2e"),
    ("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\nring_pin_fit = "k5"', "profile_modification_mm of at least"),
    ("tooth_to_tooth = 0.3", "tooth_to_tooth = 0.3\nring_pin_fit = 5", "tolerances.ring_pin_fit"),
    (
        "tooth_to_tooth = 0.3",
        'tooth_to_tooth = 0.3\nring_pin_fit = "h5"\npin_distribution = "empirical"',
        "tolerances.pin_distribution",
    ),
    ("bore_grades = [7]", "", "tolerances.bore_grades: missing"),
    ("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\noutput_pin_fit = "g0"', "tolerances.output_pin_fit: IT0"),
    (
        "tooth_to_tooth = 0.3",
        'tooth_to_tooth = 0.3\nring_pin_fit = "h5"\npin_distribution = "triangular"',
        "tolerances.pin_distribution: must be uniform, normal or worst",
    ),
    ("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\noutput_pin_fit = "d18"', "tolerances.output_pin_fit"),
]


@pytest.mark.parametrize(("old", "new", "words"), BAD)
def test_bad_study_is_refused_with_one_line(tmp_path, capsys, old, new, words):
    # In this process (each case's own process cost 4 s of imports in CI); the first case
    # also as the command a user types, its exit code and standard error from the process.
    assert old in SMALL
    path = write_study(tmp_path, SMALL.replace(old, new))
    out = tmp_path / "reports"
    command = ["run", str(path), "--out", str(out)]
    if (old, new, words) == BAD[0]:
        result = subprocess.run([sys.executable, "-m", "montecarlo", *command], capture_output=True, text=True)
        code, stderr = result.returncode, result.stderr
    else:
        code, stderr = main(command), capsys.readouterr().err
    assert code == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr
    assert str(path) in lines[0] and words in lines[0]
    assert not out.exists()


def test_fits_place_the_zones(tmp_path):
    # H7 bores on IT7's own grade, g6 output pins, h5 ring pins (ISO 286-1: g at 8 mm es = −5 µm,
    # IT6 = 9 µm; h5 at 4 mm: IT5 = 5 µm); a G bore's clearance starts at half its EI (+5 µm at 9.4 mm).
    text = SMALL.replace("bore_grades = [7]\n", 'bore_fit = "H7"\noutput_pin_fit = "g6"\nring_pin_fit = "h5"\n')
    study = load_study(write_study(tmp_path, text))
    assert study.bore_grades == (7,) and study.bore_offset(7) == 0.0
    assert study.output_pin_range == pytest.approx((0.0025, 0.007))
    assert study.ring_pin_range == pytest.approx((0.0, 0.0025))
    loose = load_study(
        write_study(tmp_path, SMALL.replace("bore_grades = [7]", 'bore_grades = [7]\nbore_fit = "G{grade}"'))
    )
    assert loose.bore_offset(7) == pytest.approx(0.0025)
    assert loose.clearance_limit == pytest.approx(0.0025 + 0.015 / 2)  # IT7 at 9.4 mm: 15 µm
    # A designed clearance makes room for a bore class below the size: 50 µm radial against JS7's −7.5 µm.
    room = SMALL.replace("bore_diameter_mm = 9.4", "bore_diameter_mm = 9.5").replace(
        "bore_grades = [7]", 'bore_grades = [7]\nbore_fit = "JS{grade}"'
    )
    assert load_study(write_study(tmp_path, room, "room.toml")).bore_offset(7) == pytest.approx(-0.00375)


def test_size_beyond_iso_286_is_refused(tmp_path):
    # A 3.6 m disc: m·z1 = 3600 mm is past the 3150 mm of ISO 286-1.
    text = SMALL.replace("module_mm = 2.0", "module_mm = 144.0").replace("bolt_circle_diameter_mm = 30.0", "")
    text = text.replace("output_pins = 6\n", "").replace("output_pin_diameter_mm = 8.0\n", "")
    text = text.replace("bore_diameter_mm = 9.4\n", "").replace("lost_motion_arcmin = 4.0\n", "")
    with pytest.raises(Exception, match="beyond ISO 286"):
        load_study(write_study(tmp_path, text))


def test_cli_option_errors_are_one_line(tmp_path):
    path = write_study(tmp_path)
    for option in (["--samples", "0"], ["--workers", "x"], ["--seed", "-3"]):
        result = subprocess.run(
            [sys.executable, "-m", "montecarlo", "run", str(path), *option], capture_output=True, text=True
        )
        assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
