"""``montecarlo run``: the files of a run, resume after kill -9, the lock, --if-changed, workers."""

import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from montecarlo.cli import main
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
    study = clean_run / "study.toml"
    before = (clean_run / "summary.json").read_text()
    assert main(["run", str(study), "--out", str(clean_run.parent), "--quiet"]) == 2
    assert "--force" in capsys.readouterr().err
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
    (folder / ".lock").write_text(str(os.getppid()))  # a live process holds it
    assert main(["run", str(study), "--out", str(tmp_path / "reports"), "--quiet"]) == 2
    assert "another run" in capsys.readouterr().err
    assert not (folder / "summary.json").exists()


def test_resume_after_kill_equals_a_clean_run(tmp_path, clean_run):
    study = write_study(tmp_path)
    out = tmp_path / "reports"
    command = [*RUN, str(study), "--out", str(out), "--chunk-samples", "500", "--quiet"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    chunks = out / "small" / "chunks"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(chunks.glob("*.parquet"))) < 1:
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert not (out / "small" / "summary.json").exists()
    done = len(list(chunks.glob("*.parquet")))
    assert 1 <= done < 4  # killed in the middle
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    resumed, resumed_full = metrics(out / "small")
    clean, clean_full = metrics(clean_run)
    pd.testing.assert_frame_equal(resumed, clean)
    for column in ("profile_error_mm", "bore_error_mm"):
        assert all((a == b).all() for a, b in zip(resumed_full[column], clean_full[column], strict=True))
    assert json.loads((out / "small" / "provenance.json").read_text())["chunks_resumed"] == done


def test_two_workers_give_the_same_numbers(tmp_path, clean_run):
    study = write_study(tmp_path)
    out = tmp_path / "reports"
    assert main(["run", str(study), "--out", str(out), "--chunk-samples", "500", "--workers", "2", "--quiet"]) == 0
    pd.testing.assert_frame_equal(metrics(out / "small")[0], metrics(clean_run)[0])
    assert (
        json.loads((out / "small" / "summary.json").read_text())["cells"]
        == json.loads((clean_run / "summary.json").read_text())["cells"]
    )


def test_a_folder_runs_every_study_and_a_bad_one_stops_all(tmp_path):
    studies = tmp_path / "studies"
    studies.mkdir()
    write_study(
        studies, SMALL.replace('name = "small"', 'name = "one"').replace("samples = 600", "samples = 50"), "a.toml"
    )
    write_study(
        studies, SMALL.replace('name = "small"', 'name = "two"').replace("samples = 600", "samples = 50"), "b.toml"
    )
    bad = write_study(studies, SMALL.replace("z1 = 25", "z1 = -25"), "c.toml")
    out = tmp_path / "reports"
    assert main(["run", str(studies), "--out", str(out), "--quiet"]) == 2
    assert not out.exists()
    bad.unlink()
    assert main(["run", str(studies), "--out", str(out), "--quiet"]) == 0
    index = (out / "index.html").read_text()
    assert "one" in index and "two" in index


def test_hostile_title_is_escaped(tmp_path):
    from montecarlo.report import write_index

    text = SMALL.replace('title = "Small test drive"', 'title = "<script>alert(1)</script> & co"').replace(
        "samples = 600", "samples = 30"
    )
    study = write_study(tmp_path, text)
    out = tmp_path / "reports"
    assert main(["run", str(study), "--out", str(out), "--quiet"]) == 0
    for page in (out / "small" / "report.html", out / "index.html"):
        html = page.read_text()
        assert "<script>" not in html and "&lt;script&gt;alert(1)&lt;/script&gt; &amp; co" in html
    write_index(out)
