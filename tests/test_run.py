"""``montecarlo run``: the files of a run, resume after kill -9, the lock, --if-changed, workers."""

import json
import os
import signal
import subprocess
import sys

import pandas as pd
import pytest

from montecarlo.cli import main
from montecarlo.errors import RunRefused
from montecarlo.run.lock import Lock
from studies import SMALL, write_study

RUN = [sys.executable, "-m", "montecarlo", "run"]


def metrics(folder):
    frame = pd.read_parquet(folder / "samples.parquet")
    return frame.drop(columns=["profile_error_mm", "bore_error_mm"]), frame


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clean")
    study = write_study(folder)
    assert main(["run", str(study), "--out", str(folder / "reports"), "--chunk-samples", "500", "--quiet"]) == 0
    return folder / "reports" / "small"


def test_run_writes_every_file(clean_run):
    for name in ("samples.parquet", "results.parquet", "summary.json", "provenance.json", "report.html",
                 "report.pdf", "study.toml"):  # fmt: skip
        assert (clean_run / name).exists(), name
    summary = json.loads((clean_run / "summary.json").read_text())
    assert {"study", "seed", "samples", "cells", "recommended"} <= summary.keys()
    cell = summary["cells"][0]
    for key in ("profile_grade", "bore_grade", "samples", "yield", "yield_ci_low", "yield_ci_high",
                "fluctuation_percent_p50", "fluctuation_percent_max", "lost_motion_arcmin_p50",
                "lost_motion_arcmin_max", "cost"):  # fmt: skip
        assert key in cell
    # The recommendation follows from the cells of the same file.
    feasible = [c for c in summary["cells"] if c["yield_ci_low"] >= summary["limits"]["target_yield"]]
    if feasible:
        cheapest = min(c["cost"] for c in feasible)
        assert summary["recommended"]["cost"] == cheapest
    provenance = json.loads((clean_run / "provenance.json").read_text())
    assert provenance["status"] == "complete" and provenance["seed"] == 7
    assert provenance["audit"]["samples"] >= 64
    assert (clean_run.parent / "index.html").exists()


def test_finished_run_is_not_overwritten(clean_run, capsys):
    # Issue 17: running it again is not an error (it was exit 2); its stored answer stands.
    study = clean_run / "study.toml"
    before = (clean_run / "summary.json").read_text()
    assert main(["run", str(study), "--out", str(clean_run.parent)]) == 0
    assert "--force runs it again" in capsys.readouterr().err
    assert (clean_run / "summary.json").read_text() == before


def test_if_changed_skips_an_unchanged_study(clean_run, capsys):
    study = clean_run / "study.toml"
    stamp = (clean_run / "provenance.json").read_text()
    assert main(["run", str(study), "--out", str(clean_run.parent), "--if-changed", "--quiet"]) == 0
    assert (clean_run / "provenance.json").read_text() == stamp


def test_lock_refuses_a_second_run(tmp_path, capsys):
    study = write_study(tmp_path)
    folder = tmp_path / "reports" / "small"
    folder.mkdir(parents=True)
    with Lock(folder / ".lock"):  # another run holds it
        assert main(["run", str(study), "--out", str(tmp_path / "reports"), "--quiet"]) == 2
    assert "another run" in capsys.readouterr().err
    assert not (folder / "summary.json").exists()


def test_a_lock_left_by_a_killed_run_is_free_and_a_stale_pid_file_is_no_lock(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / ".lock").write_text("1")  # PID 1 is always alive: a PID file is not a lock
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(folder / ".lock")], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(RunRefused), Lock(folder / ".lock"):
        pass
    os.kill(holder.pid, signal.SIGKILL)
    holder.communicate()
    with Lock(folder / ".lock"):  # the kernel released it with its holder
        pass


def test_simultaneous_starts_take_the_lock_once(tmp_path):
    lock, go = tmp_path / "run" / ".lock", tmp_path / "go"
    starts = [
        subprocess.Popen([sys.executable, "-c", TRY, str(lock), str(go)], stdout=subprocess.PIPE, text=True)
        for _ in range(12)
    ]
    assert all(p.stdout.readline().strip() == "ready" for p in starts)
    go.touch()  # all try within milliseconds; the one that takes it holds it for a second
    outcomes = [p.communicate(timeout=60)[0].strip() for p in starts]
    assert outcomes.count("held") == 1 and outcomes.count("refused") == 11, outcomes


HOLD = """
import sys, time
from pathlib import Path
from montecarlo.run.lock import Lock
with Lock(Path(sys.argv[1])):
    print("held", flush=True)
    time.sleep(60)
"""

TRY = """
import sys, time
from pathlib import Path
from montecarlo.errors import RunRefused
from montecarlo.run.lock import Lock
print("ready", flush=True)
while not Path(sys.argv[2]).exists():
    time.sleep(0.002)
try:
    with Lock(Path(sys.argv[1])):
        time.sleep(1)
        print("held")
except RunRefused:
    print("refused")
"""


def test_a_run_folder_rebuilds_its_report_without_the_files_the_study_read(tmp_path, monkeypatch):
    # Issue 16: an empirical CSV named by a relative path; the report re-read the copied
    # study, whose path then pointed nowhere, and every rerun exited 2.
    from montecarlo.io.study import load_study

    source = tmp_path / "study"
    (source / "measured").mkdir(parents=True)
    (source / "measured" / "teeth.csv").write_text("fraction\n0.1\n0.4\n0.7\n0.9\n", encoding="utf-8")
    text = SMALL.replace(
        'distribution = "uniform"', 'distribution = "empirical"\nempirical_profile = "measured/teeth.csv"'
    )
    text = text.replace("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\nbore_distribution = "uniform"')
    study_file = write_study(source, text)
    out = tmp_path / "reports"
    monkeypatch.chdir(tmp_path)  # a working folder other than the study's
    assert main(["run", str(study_file), "--out", str(out), "--samples", "100", "--quiet"]) == 0
    (source / "measured" / "teeth.csv").unlink()
    assert main(["report", str(out / "small")]) == 0
    copied = load_study(out / "small" / "study.toml")
    assert copied.profile_distribution.fractions == (0.1, 0.4, 0.7, 0.9)
    assert main(["run", str(study_file), "--out", str(out), "--quiet"]) == 2  # the study itself now misses its CSV


def test_running_a_complete_study_again_prints_its_stored_answer(tmp_path, capsys):
    # Issue 17: re-running a complete study exited 2 (bad input); it is its answer.
    study = write_study(tmp_path)
    out = tmp_path / "reports"
    assert main(["run", str(study), "--out", str(out), "--samples", "100", "--quiet"]) == 0
    first = capsys.readouterr().out
    report = (out / "small" / "report.html").stat().st_mtime_ns
    assert main(["run", str(study), "--out", str(out), "--samples", "100", "--quiet"]) == 0
    assert capsys.readouterr().out == first  # the same answer line
    assert (out / "small" / "report.html").stat().st_mtime_ns == report  # nothing computed or written again
    assert main(["run", str(study), "--out", str(out), "--samples", "200", "--quiet"]) == 2  # another version
    err = capsys.readouterr().err
    assert "--if-changed" in err and len(err.strip().splitlines()) == 1


def test_an_undecided_combination_gets_more_samples_until_decided(tmp_path):
    # Issue 17: at 500 samples IT6/IT7 of the small drive reads 77.6 % (73.7–81.0 %), which
    # straddles a target of 78 %; IT8/IT7 (21 %) is clear of it from the start.
    text = SMALL.replace("samples = 600", "samples = 500").replace("target_yield = 0.5", "target_yield = 0.78")
    study = write_study(tmp_path, text)
    out = tmp_path / "adaptive"
    assert main(["run", str(study), "--out", str(out), "--until-decided", "--max-samples", "2000", "--quiet"]) == 0
    summary = json.loads((out / "small" / "summary.json").read_text(encoding="utf-8"))
    cells = {(c["profile_grade"], c["bore_grade"]): c for c in summary["cells"]}
    assert cells[(8, 7)]["samples"] == 500  # decided at once: no more samples
    grown = cells[(6, 7)]
    assert grown["samples"] > 500 and (grown["decided"] or grown["samples"] == 2000)
    assert json.loads((out / "small" / "provenance.json").read_text())["adaptive"]["rounds"] >= 1
    # The samples a fixed run of that size draws: the same blocks of the same stream.
    fixed = tmp_path / "fixed"
    assert main(["run", str(study), "--out", str(fixed), "--samples", str(grown["samples"]), "--quiet"]) == 0

    def rows(folder):
        frame = pd.read_parquet(folder / "small" / "samples.parquet")
        frame = frame[frame["profile_grade"] == 6].sort_values("sample").reset_index(drop=True)
        return frame[["sample", "fluctuation_percent", "lost_motion_arcmin", "passed"]]

    # The audits differ (their random share is drawn over every sample of the run), and an
    # audited sample takes the exact figures: equal to ~1e-8.
    pd.testing.assert_frame_equal(rows(out), rows(fixed), check_exact=False, rtol=1e-6)


def test_an_adaptive_study_needs_whole_blocks(tmp_path, capsys):
    study = write_study(tmp_path)  # 600 samples: not whole blocks of 500
    assert main(["run", str(study), "--out", str(tmp_path / "o"), "--until-decided", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "multiple of 500" in err and len(err.strip().splitlines()) == 1
