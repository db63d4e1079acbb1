"""Fault injection: a run interrupted in each phase, damaged state of each kind, bad paths.

Every case ends in one of two ways: the run resumes and gives the numbers of a run that
was never disturbed, or it is refused with one line naming the file or option, exit 2,
nothing overwritten. (Concurrent starts and a killed lock holder: ``test_run.py``.)
"""

import errno
import json

import pandas as pd
import pytest

from montecarlo.analysis.overview import analyse_run
from montecarlo.cli import main
from montecarlo.io.study import load_study
from montecarlo.mc import audit
from montecarlo.run import runner
from studies import SMALL as SMALL_TEXT
from studies import write_study

SAMPLES = ["--samples", "1000", "--chunk-samples", "500", "--quiet"]  # 2 combinations × 2 chunks


def _run(study_file, out, **options):
    """``montecarlo run`` with :data:`SAMPLES`, without its report (not what these tests look at)."""
    study = load_study(study_file).with_samples(1000)
    return runner.run_study(study, out, chunk_samples=500, report=None, **options)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A run never disturbed: its summary and samples."""
    root = tmp_path_factory.mktemp("clean")
    _run(write_study(root), root / "out")
    return _result(root / "out" / "small")


def _result(folder):
    summary = json.loads((folder / "summary.json").read_text())
    return summary["cells"], summary["recommended"], pd.read_parquet(folder / "samples.parquet")


def _same(folder, clean):
    cells, chosen, samples = _result(folder)
    assert cells == clean[0] and chosen == clean[1]
    pd.testing.assert_frame_equal(samples, clean[2])


class Interrupted(BaseException):
    """Stands for a kill: nothing below the injection point runs."""


@pytest.mark.parametrize(
    ("module", "name"),
    [(runner, "write_samples"), (audit, "verdict"), (runner, "analyse_run"), (runner, "summary")],
    ids=["chunks", "audit", "analysis", "summary"],
)
def test_a_run_interrupted_in_each_phase_resumes_to_the_same_numbers(tmp_path, monkeypatch, clean, module, name):
    study = write_study(tmp_path)
    real = getattr(module, name)
    calls = {"n": 0}

    def once(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2 or (name != "write_samples" and calls["n"] == 1):
            raise Interrupted
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, once)
    with pytest.raises(Interrupted):
        _run(study, tmp_path / "out")
    monkeypatch.setattr(module, name, real)
    assert not (tmp_path / "out" / "small" / "provenance.json").exists()
    _run(study, tmp_path / "out")
    _same(tmp_path / "out" / "small", clean)


@pytest.fixture
def stopped(tmp_path, monkeypatch):
    """A run stopped after its chunks and its audit, before the analysis."""
    study = write_study(tmp_path)

    def stop(*args, **kwargs):
        raise Interrupted

    monkeypatch.setattr(runner, "analyse_run", stop)
    with pytest.raises(Interrupted):
        _run(study, tmp_path / "out")
    monkeypatch.setattr(runner, "analyse_run", analyse_run)
    return study, tmp_path / "out" / "small"


def test_a_truncated_checkpoint_is_named_and_computed_again(stopped, clean):
    study, folder = stopped
    chunk = sorted((folder / "chunks").glob("*.parquet"))[1]
    chunk.write_bytes(chunk.read_bytes()[:300])
    said = []
    _run(study, folder.parent, progress=said.append)
    assert f"{chunk}: damaged or not this run's; computed again" in said
    _same(folder, clean)


def test_a_checkpoint_copied_over_another_is_computed_again(stopped, clean):
    study, folder = stopped
    first, second = sorted((folder / "chunks").glob("*.parquet"))[:2]
    second.write_bytes(first.read_bytes())  # the yield changed from 92.3 % to 93.6 % so (issue 16)
    _run(study, folder.parent)
    _same(folder, clean)


def test_a_damaged_audit_is_solved_again(stopped, clean):
    study, folder = stopped
    for path in (folder / "chunks" / "audit").glob("*.parquet"):
        path.write_text("not parquet")
    _run(study, folder.parent)
    _same(folder, clean)


def test_a_damaged_summary_of_a_complete_run_recomputes_its_end(tmp_path, clean):
    study = write_study(tmp_path)
    out = tmp_path / "out"
    _run(study, out)
    (out / "small" / "summary.json").write_text("{ damaged")
    said = []
    _run(study, out, if_changed=True, progress=said.append)
    assert any("summary.json: damaged or missing" in line for line in said)
    _same(out / "small", clean)


def test_a_damaged_run_stamp_is_refused_naming_it_and_force_starts_afresh(stopped, clean, capsys):
    study, folder = stopped
    (folder / "run.json").write_text("[1, 2")
    assert main(["run", str(study), "--out", str(folder.parent), *SAMPLES]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "run.json is missing or damaged" in err and "--force" in err
    _run(study, folder.parent, force=True)
    _same(folder, clean)


def test_checkpoints_of_another_size_are_not_discarded_without_a_word(stopped, capsys):
    study, folder = stopped
    before = sorted(p.name for p in (folder / "chunks").glob("*.parquet"))
    assert main(["run", str(study), "--out", str(folder.parent), "--quiet"]) == 2  # the study's own 600 samples
    err = capsys.readouterr().err.strip()
    assert "samples 1000 → 600" in err and "--force" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in (folder / "chunks").glob("*.parquet")) == before


def test_rewriting_a_referenced_file_changes_the_run_identity(tmp_path):
    from studies import SMALL

    (tmp_path / "teeth.csv").write_text("fraction\n0.1\n0.9\n", encoding="utf-8")
    text = SMALL.replace('distribution = "uniform"', 'distribution = "empirical"\nempirical_profile = "teeth.csv"')
    text = text.replace("tooth_to_tooth = 0.3", 'tooth_to_tooth = 0.3\nbore_distribution = "uniform"')
    path = write_study(tmp_path, text)
    before = runner.inputs_digest(load_study(path))
    (tmp_path / "teeth.csv").write_text("fraction\n0.2\n0.9\n", encoding="utf-8")
    assert runner.inputs_digest(load_study(path)) != before
    assert runner.inputs_digest(load_study(path), "exact") != runner.inputs_digest(load_study(path))


def test_one_bad_study_does_not_stop_the_others(tmp_path, capsys):
    folder = tmp_path / "studies"
    folder.mkdir()
    write_study(folder, name="a.toml")
    write_study(folder, (folder / "a.toml").read_text().replace('name = "small"', 'name = "other"'), name="b.toml")
    out = tmp_path / "out"
    (out / "small" / "chunks").mkdir(parents=True)
    (out / "small" / "chunks" / "IT6-IT7-000000.parquet").write_text("someone else's")  # refused: no stamp
    assert main(["run", str(folder), "--out", str(out), *SAMPLES]) == 2
    err = capsys.readouterr().err
    assert "small" in err and (out / "other" / "provenance.json").exists()


def test_bad_paths_are_one_line_exit_2_and_nothing_written(tmp_path, capsys):
    study = write_study(tmp_path)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    cases = tmp_path / "cases.csv"
    cases.write_text("z1,module_mm,addendum_factor,pin_factor,profile_error_mm\n25,2,0.3,1,0.001\n", encoding="utf-8")
    commands = [
        (["run", str(study), "--out", str(blocker), "--quiet"], str(blocker)),  # --out names a file
        (["run", str(study), "--out", str(blocker / "sub"), "--quiet"], str(blocker)),  # a path under a file
        (["run", str(study), "--scheduler", "not a url", "--quiet"], "--scheduler"),
        (["run", str(study), "--scheduler", "inproc://x", "--quiet"], "--scheduler"),
        (["evaluate", str(cases), "-o", str(tmp_path)], str(tmp_path)),  # -o names a folder
        (["evaluate", str(cases), "-o", str(cases)], "is the input"),
        (["evaluate", str(cases), "-o", str(blocker / "out.csv")], "a_file is not a folder"),
    ]
    for command, words in commands:
        assert main(command) == 2, command
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err and "internal error" not in err, (command, err)
    assert blocker.read_text() == "x" and cases.read_text().startswith("z1,")


def test_output_through_a_symlink_goes_to_its_target(tmp_path):
    cases = tmp_path / "cases.csv"
    cases.write_text("z1,module_mm,addendum_factor,pin_factor,profile_error_mm\n25,2,0.3,1,0.001\n", encoding="utf-8")
    target = tmp_path / "results.csv"
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    assert main(["evaluate", str(cases), "-o", str(link)]) == 0
    assert link.is_symlink() and target.read_text().startswith("z1,")


def test_a_full_disk_is_named_and_exit_2(tmp_path, monkeypatch, capsys):
    study = write_study(tmp_path)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_parquet", full)
    monkeypatch.setattr("pyarrow.parquet.write_table", full)
    assert main(["run", str(study), "--out", str(tmp_path / "out"), *SAMPLES]) == 2
    err = capsys.readouterr().err.strip()
    assert "No space left on device" in err and str(tmp_path / "out") in err and len(err.splitlines()) == 1


def test_report_of_a_damaged_run_folder_names_the_file(tmp_path, capsys):
    study = write_study(tmp_path)
    _run(study, tmp_path / "out")
    folder = tmp_path / "out" / "small"
    (folder / "summary.json").write_text("{ damaged")
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "summary.json: damaged" in err


def test_an_exact_run_is_skipped_by_if_changed_when_unchanged(tmp_path):
    study = write_study(tmp_path)
    out = tmp_path / "out"
    options = ["--samples", "100", "--quiet", "--solver", "exact"]
    assert main(["run", str(study), "--out", str(out), *options]) == 0
    stamp = (out / "small" / "provenance.json").read_text()
    assert json.loads(stamp)["inputs"] == runner.inputs_digest(load_study(study).with_samples(100), "exact")
    assert main(["run", str(study), "--out", str(out), *options, "--if-changed"]) == 0
    assert (out / "small" / "provenance.json").read_text() == stamp  # skipped, not run again


def test_a_file_named_for_a_distribution_the_study_does_not_use_is_not_read(tmp_path):
    from studies import SMALL

    text = SMALL.replace('distribution = "uniform"', 'distribution = "uniform"\nempirical_profile = "gone.csv"')
    study = write_study(tmp_path, text)
    _run(study, tmp_path / "out")
    assert not (tmp_path / "out" / "small" / "inputs").exists()


def test_an_adaptive_run_interrupted_in_a_later_round_resumes_to_the_same_numbers(tmp_path, monkeypatch):
    text = SMALL_TEXT.replace("samples = 600", "samples = 500").replace("target_yield = 0.5", "target_yield = 0.78")
    study = write_study(tmp_path, text)
    options = {"chunk_samples": 500, "report": None}
    adaptive = load_study(study).adaptive(1500)
    clean = runner.run_study(adaptive, tmp_path / "clean", **options).summary
    real, calls = runner.write_samples, {"n": 0}

    def once(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:  # the two base chunks are stored; the first of the later round is not
            raise Interrupted
        return real(*args, **kwargs)

    monkeypatch.setattr(runner, "write_samples", once)
    with pytest.raises(Interrupted):
        runner.run_study(adaptive, tmp_path / "out", **options)
    monkeypatch.setattr(runner, "write_samples", real)
    resumed = runner.run_study(adaptive, tmp_path / "out", **options).summary
    assert resumed["cells"] == clean["cells"] and resumed["recommended"] == clean["recommended"]
