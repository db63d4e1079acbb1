"""``montecarlo evaluate`` and ``montecarlo reproduce`` end to end, bad input included."""

import csv
import subprocess
import sys

import pytest

from montecarlo.cli import main

HEADER = "z1,module_mm,addendum_factor,pin_factor,profile_error_mm,output_pins,output_pin_diameter_mm,bolt_circle_diameter_mm,bore_diameter_mm,bore_error_mm"  # noqa: E501
GOOD_ROWS = [
    "43,3,0.25,1,0.009,8,20,80,22.25,0.0045",  # Table 13, first cell
    "9,1,0.3,1,0.003,,,,,",  # Table 9, z1 = 9, IT5: no output mechanism
    "43,3,0.25,1,0.05,8,20,80,22.25,0.026",  # Table 13, last cell
]


def write(path, lines):
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def read(path):
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_evaluate_keeps_rows_in_order_and_leaves_backlash_empty_without_bores(tmp_path):
    source = write(tmp_path / "cases.csv", [HEADER, *GOOD_ROWS])
    target = tmp_path / "out" / "results.csv"
    assert main(["evaluate", str(source), "-o", str(target)]) == 0
    rows = read(target)
    assert [r["profile_error_mm"] for r in rows] == ["0.009", "0.003", "0.05"]
    assert float(rows[0]["dphi_rad"]) == pytest.approx(0.005207, rel=5e-4)  # Table 13
    assert float(rows[2]["dphi_rad"]) == pytest.approx(0.029456, rel=5e-4)  # Table 13
    assert float(rows[1]["fluctuation_percent"]) == pytest.approx(0.406642, rel=0.01)  # Table 9
    assert rows[1]["phi0_rad"] == rows[1]["dphi_rad"] == rows[1]["lost_motion_arcmin"] == ""
    assert all(float(r["te_pp_arcsec"]) > 0 for r in rows)


def test_evaluate_direct_form(tmp_path):
    # Table 4's z1 = 21 drive in direct form equals the module form.
    module = write(
        tmp_path / "m.csv", ["z1,module_mm,addendum_factor,pin_factor,profile_error_mm", "21,1.5,0.3,1,0.005"]
    )
    direct = write(
        tmp_path / "d.csv",
        ["z1,pin_circle_radius_mm,eccentricity_mm,pin_radius_mm,profile_error_mm", "21,16.5,0.525,1.5,0.005"],
    )
    assert main(["evaluate", str(module), "-o", str(tmp_path / "m_out.csv")]) == 0
    assert main(["evaluate", str(direct), "-o", str(tmp_path / "d_out.csv")]) == 0
    a, b = read(tmp_path / "m_out.csv")[0], read(tmp_path / "d_out.csv")[0]
    assert float(a["fluctuation_percent"]) == pytest.approx(float(b["fluctuation_percent"]), rel=1e-9)


BAD = [
    (["43,3,0.25,1,abc,8,20,80,22.25,0.0045"], 2, "profile_error_mm", "not a number"),
    (["43,3,0.25,1,0.009,8,20,80,22.25,-0.001"], 2, "bore_error_mm", "negative"),
    (["43,3,0.25,1,nan,8,20,80,22.25,0.001"], 2, "profile_error_mm", "finite"),
    (["43.5,3,0.25,1,0.009,8,20,80,22.25,0.0045"], 2, "z1", "whole number"),
    (["9,1,0.3,1.6,0.003,,,,,"], 2, "pin_factor", "undercut"),
    (["43,3,0.25,1,0.009,8,20,80,,0.0045"], 2, "bore_diameter_mm", "missing"),
    (["43,3,0.25,1,0.009,8,20,80,21,0.0045"], 2, "bore_diameter_mm", "smaller"),
    (["9,1,0.3,1,0.003,,,,,0.001"], 2, "bore_error_mm", "no output mechanism"),
    (["9,1,0.3,1,0.9,,,,,"], 2, "profile_error_mm", "eccentricity"),
    ([*GOOD_ROWS, "43,3,1.5,1,0.009,8,20,80,22.25,0.0045"], 5, "addendum_factor", "between 0 and 1"),
    # Issue 16: a short row lost its output mechanism; '3_0' read as 30; no bound on z1.
    (["43,3,0.25,1,0.009"], 2, "output_pins", "fewer cells than columns"),
    (["43,3_0,0.25,1,0.009,8,20,80,22.25,0.0045"], 2, "module_mm", "not a number"),
    (["1000000,3,0.25,1,0.009,,,,,"], 2, "z1", "at most 300"),
]


@pytest.mark.parametrize(("rows", "line", "column", "words"), BAD)
def test_bad_row_names_line_and_column_and_writes_nothing(tmp_path, capsys, rows, line, column, words):
    source = write(tmp_path / "cases.csv", [HEADER, *rows])
    target = tmp_path / "results.csv"
    assert main(["evaluate", str(source), "-o", str(target)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert f"cases.csv:{line}: column {column}:" in err
    assert words in err
    assert not target.exists()


def test_bad_file_level_input(tmp_path, capsys):
    target = tmp_path / "results.csv"
    cases = [
        (write(tmp_path / "unknown.csv", ["z1,modul_mm", "9,1"]), "column modul_mm: unknown column"),
        (write(tmp_path / "empty.csv", [""]), "empty"),
        (write(tmp_path / "header_only.csv", [HEADER]), "no cases"),
        (tmp_path / "missing.csv", "cannot be read"),
        # A probe of 2026-12-21: the column given twice went unnamed; a semicolon-separated file
        # read as one unknown column; a 100,000-character cell was quoted whole.
        (write(tmp_path / "twice.csv", ["z1,module_mm,z1", "9,1,9"]), "column z1: given twice"),
        (write(tmp_path / "semicolons.csv", ["z1;module_mm", "9;1"]), "separate the columns by commas"),
        (write(tmp_path / "long.csv", ["z1," + "m" * 100_000, "9,1"]), "characters]"),
        (
            write(tmp_path / "spaces.csv", [HEADER, '43,3,0.25,1,"' + "1 " * 50_000 + '",8,20,80,22.25,0.0045']),
            "characters]",
        ),
    ]
    for source, words in cases:
        assert main(["evaluate", str(source), "-o", str(target)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err and len(err) < 4100, err[:300]
        assert not target.exists()


def test_existing_output_survives_a_bad_input(tmp_path):
    target = write(tmp_path / "results.csv", ["precious"])
    source = write(tmp_path / "cases.csv", [HEADER, BAD[0][0][0]])
    assert main(["evaluate", str(source), "-o", str(target)]) == 2
    assert target.read_text() == "precious\n"


def test_bad_option_is_one_line_and_exit_2():
    result = subprocess.run(
        [sys.executable, "-m", "montecarlo", "evaluate", "x.csv", "-o", "y.csv", "--angles-per-pitch", "two"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.stderr


def test_reproduce_writes_every_cell(tmp_path, capsys):
    target = tmp_path / "reproduce.csv"
    assert main(["reproduce", "-o", str(target)]) == 0
    rows = read(target)
    assert len(rows) == 145
    assert sum(1 for r in rows if r["quantity"] == "dphi_rad") == 50
    compared = [abs(float(r["relative_error_percent"])) for r in rows if r["relative_error_percent"]]
    assert len(compared) == 75  # Tables 9, 10 and 13 (z1 = 43) are in this copy
    fluctuation = [
        abs(float(r["relative_error_percent"])) for r in rows if r["relative_error_percent"] and r["table"] != "13"
    ]
    dphi = [abs(float(r["relative_error_percent"])) for r in rows if r["relative_error_percent"] and r["table"] == "13"]
    assert max(fluctuation) < 1.0 and max(dphi) < 0.05  # the acceptance limits, in %
    out = capsys.readouterr().out
    assert "held back" in out and "largest relative error" in out


def test_a_byte_order_mark_is_read_alike_in_every_text_file(tmp_path):
    from montecarlo.io.study import load_study, read_fractions
    from studies import SMALL

    cases = tmp_path / "cases.csv"
    cases.write_text("\ufeff" + "\n".join([HEADER, GOOD_ROWS[0]]) + "\n", encoding="utf-8")
    assert main(["evaluate", str(cases), "-o", str(tmp_path / "out.csv")]) == 0
    study = tmp_path / "study.toml"
    study.write_text("\ufeff" + SMALL, encoding="utf-8")
    assert load_study(study).name == "small"
    fractions = tmp_path / "fractions.csv"
    fractions.write_text("\ufefffraction\n0.25\n\n0.5\n", encoding="utf-8")
    assert read_fractions(fractions) == (0.25, 0.5)


def test_empirical_csv_errors_name_the_line_of_the_file(tmp_path):
    from montecarlo.io.study import read_fractions

    fractions = tmp_path / "fractions.csv"
    fractions.write_text("fraction\n0.25\n\n\n3_0\n", encoding="utf-8")  # blank lines 3 and 4
    with pytest.raises(ValueError, match=r"fractions.csv:5: column fraction: '3_0' is not a number"):
        read_fractions(fractions)


def test_sobol_minimum_holds_for_samples_given_on_the_command_line(tmp_path, capsys):
    from studies import SMALL

    text = SMALL.replace("samples = 600", "samples = 1000").replace(
        'distribution = "uniform"', 'distribution = "uniform"\nsampling = "sobol"'
    )
    study = tmp_path / "sobol.toml"
    study.write_text(text, encoding="utf-8")
    out = tmp_path / "reports"
    assert main(["run", str(study), "--out", str(out), "--samples", "50", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--samples" in err and "1,000" in err
    assert not out.exists()


def test_every_command_help_lists_its_columns_and_keys(capsys):
    # Issue 17: `evaluate --help` said only "columns: see README".
    from montecarlo.io.cases import KNOWN, LOADED, RESULTS
    from montecarlo.io.study import KEYS as STUDY_KEYS

    def helped(*command):
        with pytest.raises(SystemExit):
            main([*command, "--help"])
        return capsys.readouterr().out

    text = helped("evaluate")
    missing = [c for c in (*KNOWN, *RESULTS, *LOADED) if c not in text]
    assert not missing, missing
    text = helped("run")
    missing = [f"{key}" for keys in STUDY_KEYS.values() for key in keys if key not in text]
    assert not missing, missing
    assert "summary.json" in helped("report")


def test_a_what_if_is_validated_recorded_and_compared(tmp_path, capsys):
    # Issue 17: --set overrides a study's values like the file would; compare shows what changed.
    import csv
    import json

    from studies import write_study

    study = write_study(tmp_path)
    base, what_if = tmp_path / "base", tmp_path / "what-if"
    assert main(["run", str(study), "--out", str(base), "--samples", "100", "--quiet"]) == 0
    options = ["--set", "limits.lost_motion_arcmin=9", "--set", "limits.target_yield=0.5"]
    assert main(["run", str(study), "--out", str(what_if), "--samples", "100", "--quiet", *options]) == 0
    provenance = json.loads((what_if / "small" / "provenance.json").read_text(encoding="utf-8"))
    assert provenance["overrides"] == ["limits.lost_motion_arcmin=9", "limits.target_yield=0.5"]
    summary = json.loads((what_if / "small" / "summary.json").read_text(encoding="utf-8"))
    assert summary["limits"]["lost_motion_arcmin"] == 9 and summary["limits"]["target_yield"] == 0.5
    capsys.readouterr()
    assert main(["compare", str(base / "small"), str(what_if / "small"), "-o", str(tmp_path / "c.csv")]) == 0
    out = capsys.readouterr().out
    assert "changed limits.lost_motion_arcmin" in out and "--set limits.target_yield=0.5" in out
    rows = list(csv.DictReader((tmp_path / "c.csv").read_text(encoding="utf-8").splitlines()))
    assert len(rows) == 2 and all(r["yield_b"] for r in rows)
    # a bad value is refused like the file's, naming the option; nothing is written
    assert main(["run", str(study), "--out", str(tmp_path / "bad"), "--set", "limits.target_yield=2"]) == 2
    err = capsys.readouterr().err
    assert "--set limits.target_yield=2" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("value", ["١٥", "½", "3.5.1"])
def test_a_what_if_number_is_a_plain_decimal_as_a_cell_is(tmp_path, capsys, value):
    # A probe of 2026-12-21: --set fell back on float(), which reads Arabic-Indic digits '١٥' as 15.
    from studies import write_study

    study = write_study(tmp_path)
    assert main(["run", str(study), "--out", str(tmp_path / "out"), "--set", f"limits.lost_motion_arcmin={value}"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"--set limits.lost_motion_arcmin={value}" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "out").exists()
