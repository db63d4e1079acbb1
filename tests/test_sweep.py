"""Features swept beside the profile and the bores (docs/model.md §6.8): each combination of
their grades a study of its own, the cheapest of all chosen, a coordinate descent where the
combinations are many."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from montecarlo.cli import main
from montecarlo.errors import StudyError
from montecarlo.io.study import load_study
from montecarlo.mc.study import default_cost
from montecarlo.model.tolerances import standard_tolerance
from montecarlo.run.sweep import FULL_SWEEP, combinations, sweep
from studies import SMALL, write_study

SWEPT = """bore_grades = [7]
ring_pin_fit = "h{grade}"
ring_pin_grades = [5, 6, 7, 8]
pin_position_grades = [3, 4, 5]
eccentricity_grades = [4, 5]"""


def _study(tmp_path, swept=SWEPT, extra="", name="swept.toml"):
    """The small test drive sweeping ``swept`` (its [tolerances] lines after the profile
    grades), with room for the pins' places: a 10 µm profile modification, bores 20 µm wider."""
    text = SMALL.replace("bore_grades = [7]", swept)
    text = text.replace("bore_diameter_mm = 9.4", "bore_diameter_mm = 9.44\nprofile_modification_mm = 0.01")
    return load_study(write_study(tmp_path, text + extra, name))


def test_a_swept_grade_is_the_study_at_that_grade(tmp_path):
    study = _study(tmp_path)
    fixed = study.at({"ring_pin": 6, "pin_position": 5, "eccentricity": 4})
    assert fixed.name == "small-rp6-pp5-ec4" and not fixed.sweep
    assert fixed.ring_pin_fit == "h6"
    # A position takes the standard tolerance of its circle's diameter, the eccentricity ± half its own.
    assert fixed.pin_position == standard_tolerance(5, 2 * study.drive.pin_circle_radius)
    assert fixed.eccentricity_tolerance == standard_tolerance(4, study.drive.eccentricity) / 2
    assert fixed.digest != study.at({"ring_pin": 7, "pin_position": 5, "eccentricity": 4}).digest
    assert study.sweep_cost_of({"ring_pin": 6, "pin_position": 5, "eccentricity": 4}) == pytest.approx(
        default_cost(6) + default_cost(5) + default_cost(4)
    )
    assert len(combinations(study)) == 24 > FULL_SWEEP


def test_circles_and_output_pin_positions_are_swept_too(tmp_path):
    swept = ('bore_grades = [7]\npin_circle_fit = "js{grade}"\npin_circle_grades = [5, 6]\n'
             'bolt_circle_fit = "JS{grade}"\nbolt_circle_grades = [6, 7]\n'
             "output_pin_position_grades = [5, 6]")  # fmt: skip
    study = _study(tmp_path, swept)
    assert [name for name, _ in study.sweep] == ["pin_circle", "output_pin_position", "bolt_circle"]
    fixed = study.at({"pin_circle": 5, "output_pin_position": 6, "bolt_circle": 7})
    assert fixed.name == "small-pc5-opp6-bc7"
    assert (fixed.pin_circle_fit, fixed.bolt_circle_fit) == ("js5", "JS7")
    # js5 on the 52 mm pin circle: ±6.5 µm on the diameter, ±3.25 µm on the radius (ISO 286-2).
    assert fixed.pin_circle_range == pytest.approx((-0.00325, 0.00325))
    assert fixed.output_pin_position == standard_tolerance(6, study.drive.output.bolt_circle_diameter)
    assert fixed.features == ("pin_circle", "output_pin_position", "bolt_circle")


def _fake_run(study, runs):
    """A run whose answer is a known function of the swept grades: each grade coarser than the
    finest needs one more unit of profile and bore cost; beyond four such steps nothing meets
    the target."""

    def run(fixed):
        grades = dict(o.removeprefix("sweep.").split("_grade=") for o in fixed.overrides if o.startswith("sweep."))
        grades = {name: int(g) for name, g in grades.items()}
        runs.append(grades)
        steps = sum(grades[name] - min(g) for name, g in study.sweep)
        summary = {"recommended": None, "reason": "none"}
        if steps <= 4:
            summary["recommended"] = {"profile_grade": 6, "bore_grade": 7, "cost": 2.0 + steps, "yield": 0.9,
                                      "yield_ci_low": 0.85, "yield_ci_high": 0.95}  # fmt: skip
        return summary, Path("runs") / fixed.name

    return run


def test_many_combinations_are_searched_by_coordinate_descent_to_the_cheapest(tmp_path):
    study = _study(tmp_path)
    runs = []
    record = sweep(study, _fake_run(study, runs), lambda message: None)
    # The brute force over all 24, by the same rule.
    every = []
    for grades in combinations(study):
        steps = sum(grades[name] - min(g) for name, g in study.sweep)
        if steps <= 4:
            every.append(2.0 + steps + study.sweep_cost_of(grades))
    assert record["chosen"]["total_cost"] == pytest.approx(min(every))
    assert len(runs) == len(record["visits"]) < 24 and "coordinate descent" in record["method"]
    assert len({tuple(r.values()) for r in runs}) == len(runs)  # none run twice
    # Few combinations: every one.
    few = study.replace(sweep=(("ring_pin", (5, 6)), ("pin_position", (4, 5))))
    runs = []
    record = sweep(few, _fake_run(few, runs), lambda message: None)
    assert len(runs) == 4 and record["method"].startswith("every combination")


@pytest.mark.parametrize(
    ("swept", "extra", "message"),
    [
        ('bore_grades = [7]\nring_pin_fit = "h5"\nring_pin_grades = [5, 6]', "",
         'tolerances.ring_pin_grades: needs tolerances.ring_pin_fit with a letter and "{grade}"'),
        ('bore_grades = [7]\nring_pin_fit = "h{grade}"', "", "tolerances.ring_pin_fit: 'h{grade}' sweeps a grade"),
        ('bore_grades = [7]\nring_pin_fit = "H{grade}"\nring_pin_grades = [5]', "", "is a hole's class"),
        ("bore_grades = [7]\npin_position_mm = 0.004\npin_position_grades = [5]", "",
         "tolerances.pin_position_grades: and tolerances.pin_position_mm both give the zone"),
        ("bore_grades = [7]", "\n[cost]\nring_pin = { IT5 = 1.0 }\n", "cost.ring_pin: prices a feature the study"),
        ('bore_grades = [7]\nring_pin_fit = "h{grade}"\nring_pin_grades = [5, 6]',
         "\n[cost]\nring_pin = { IT5 = 1.0 }\n", "cost.ring_pin: gives no cost for IT6"),
        ("bore_grades = [7]\npin_position_grades = [3, 9]", "",
         "nearer the disc's centre"),  # IT9 of the pin circle's 52 mm: 37 µm, beyond the 10 µm of room
        ('bore_grades = [7]\npin_circle_fit = "js6"\npin_circle_grades = [5, 6]', "",
         'tolerances.pin_circle_grades: needs tolerances.pin_circle_fit with a letter and "{grade}", e.g. "js{grade}"'),
        ('bore_grades = [7]\nbolt_circle_fit = "q{grade}"\nbolt_circle_grades = [5]', "",
         "tolerances.bolt_circle_fit: 'q{grade}' is not an ISO 286 tolerance class"),
        ("bore_grades = [7]\noutput_pin_position_mm = 0.004\noutput_pin_position_grades = [5]", "",
         "tolerances.output_pin_position_grades: and tolerances.output_pin_position_mm both give the zone"),
        ('bore_grades = [7]\npin_circle_fit = "js{grade}"\npin_circle_grades = [5, 12]', "",
         "tolerances.pin_circle_grades: a ring pin can come"),  # js12 of 52 mm: ±150 µm on the diameter
    ],
)  # fmt: skip
def test_a_sweep_that_cannot_be_run_is_refused_in_one_line(tmp_path, swept, extra, message):
    with pytest.raises(StudyError) as caught:
        _study(tmp_path, swept, extra, "bad.toml")
    assert message in str(caught.value) and len(str(caught.value).splitlines()) == 1


def test_a_sweep_runs_each_combination_on_the_same_random_numbers_and_chooses_the_cheapest(tmp_path):
    text = SMALL.replace("bore_grades = [7]", 'bore_grades = [7]\nring_pin_fit = "h{grade}"\nring_pin_grades = [5, 8]')
    text = text.replace("samples = 600", "samples = 200") + "\n[cost]\nring_pin = { IT5 = 1.5, IT8 = 0.5 }\n"
    path = write_study(tmp_path, text, "sweep.toml")
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) in (0, 1)
    record = json.loads((out / "small-sweep.json").read_text())
    assert [v["run"] for v in record["visits"]] == ["small-rp5", "small-rp8"]
    assert (out / "small-sweep.html").exists() and (out / "small-rp5" / "report.html").exists()
    totals = [v["total_cost"] for v in record["visits"] if v["total_cost"] is not None]
    assert record["chosen"] is None or record["chosen"]["total_cost"] == min(totals)
    # The same profile and bore errors in both runs: only the ring pins' zone differs.
    a, b = (pd.read_parquet(out / run / "samples.parquet") for run in ("small-rp5", "small-rp8"))
    for name in ("profile_error_mm", "bore_error_mm"):
        np.testing.assert_array_equal(np.stack(a[name]), np.stack(b[name]))
    assert np.stack(b["ring_pin_error_mm"]).max() > np.stack(a["ring_pin_error_mm"]).max()
    # compare names a combination's grades as swept, not as a --set the command line refuses.
    from montecarlo.report.compare import compare

    lines, _ = compare(out / "small-rp5", out / "small-rp8")
    assert "A swept grades: ring_pin IT5" in lines and not any("--set sweep." in line for line in lines)


def test_a_swept_grade_given_on_the_command_line_that_leaves_no_room_names_the_option(tmp_path):
    # A helper's probe: the refusal named the file's pin_circle_grades, which are [5, 6].
    swept = 'bore_grades = [7]\npin_circle_fit = "js{grade}"\npin_circle_grades = [5, 6]'
    text = SMALL.replace("bore_grades = [7]", swept)
    text = text.replace("bore_diameter_mm = 9.4", "bore_diameter_mm = 9.44\nprofile_modification_mm = 0.01")
    path = write_study(tmp_path, text, "c.toml")
    load_study(path)  # the file's grades fit
    with pytest.raises(StudyError) as caught:
        load_study(path, ["tolerances.pin_circle_grades=[5, 12]"])
    assert str(caught.value).startswith("--set tolerances.pin_circle_grades=[5, 12]: a ring pin can come")
    assert "(with the swept pin_circle_grades IT12)" in str(caught.value)
