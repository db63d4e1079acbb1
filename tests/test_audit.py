"""The run-time audit: what it selects, how it compares, what it corrects and when it stops."""

import json

import numpy as np
import pandas as pd
import pytest

from montecarlo.cli import main
from montecarlo.errors import AuditStopped
from montecarlo.io.study import load_study
from montecarlo.mc import audit
from montecarlo.run import executors, runner
from studies import write_study


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return load_study(write_study(tmp_path_factory.mktemp("study")))


def _frame(study, values: dict[tuple[int, int], dict[str, np.ndarray]]) -> pd.DataFrame:
    parts = []
    for (pg, bg), metrics in values.items():
        n = len(next(iter(metrics.values())))
        parts.append(pd.DataFrame({"profile_grade": pg, "bore_grade": bg, "sample": np.arange(n), **metrics}))
    return pd.concat(parts, ignore_index=True)


def test_select_takes_the_samples_near_a_limit_closest_first_up_to_the_cap(small):
    limit = small.limits.lost_motion_arcmin  # 4 arcmin
    band = audit.BAND * audit.TOLERANCE["lost_motion_arcmin"] * limit
    n = 1000
    lost = np.full(n, 1.0)
    near = np.arange(100, 100 + audit.CAP + 10)  # more near-limit samples than the cap
    lost[near] = limit + band * np.linspace(-0.99, 0.99, near.size)
    lost[5] = limit + 1.01 * band  # just outside the band
    frame = _frame(small, {(6, 7): {"fluctuation_percent": np.full(n, 0.1), "lost_motion_arcmin": lost}})
    # Half the samples pass otherwise: with the yield near the target of 0.5 the
    # near-limit verdicts decide whether the combination meets it.
    frame["passed"] = (frame["lost_motion_arcmin"] <= limit) & (frame["sample"] % 2 == 0)
    chosen = audit.select(small, frame)
    picked = chosen[chosen["reason"].str.contains("near limit")]["sample"].to_numpy()
    assert picked.size == audit.CAP
    assert chosen.attrs["near_limit"][0]["near_limit"] == near.size
    assert chosen.attrs["near_limit"][0]["can_decide"]
    distance = np.abs(lost - limit)
    assert distance[picked].max() <= np.sort(distance[near])[audit.CAP - 1]  # the closest ones
    assert 5 not in picked
    assert (chosen["reason"].str.contains("random")).sum() == audit.RANDOM
    assert (chosen["reason"].str.contains("worst")).any()


def test_near_limit_samples_that_cannot_decide_are_sampled_not_all_audited(small):
    # Every sample passes but the near-limit ones: yield 0.9 ± 0.1 against a target of
    # 0.5, whatever those verdicts are.
    limit = small.limits.lost_motion_arcmin
    lost = np.full(1000, 1.0)
    lost[:100] = limit * (1 + 1e-4)
    frame = _frame(small, {(6, 7): {"fluctuation_percent": np.full(1000, 0.1), "lost_motion_arcmin": lost}})
    frame["passed"] = frame["lost_motion_arcmin"] <= limit
    chosen = audit.select(small, frame)
    assert not chosen.attrs["near_limit"][0]["can_decide"]
    assert chosen["reason"].str.contains("near limit").sum() == audit.CAP_CLEAR


def test_select_depends_on_the_samples_not_on_their_order(small):
    rng = np.random.default_rng(3)
    frame = _frame(
        small,
        {
            (6, 7): {"fluctuation_percent": rng.gamma(2, 1, 700), "lost_motion_arcmin": rng.gamma(8, 0.5, 700)},
            (8, 7): {"fluctuation_percent": rng.gamma(2, 1, 700), "lost_motion_arcmin": rng.gamma(8, 0.5, 700)},
        },
    )
    frame["passed"] = frame["lost_motion_arcmin"] <= small.limits.lost_motion_arcmin
    one = audit.select(small, frame)
    other = audit.select(small, frame.sample(frac=1.0, random_state=1))
    pd.testing.assert_frame_equal(one, other)
    worst = one[one["reason"].str.contains("worst")]
    for (pg, bg), group in frame.groupby(["profile_grade", "bore_grade"]):
        mine = worst[(worst["profile_grade"] == pg) & (worst["bore_grade"] == bg)]["sample"]
        assert group.loc[group["lost_motion_arcmin"].idxmax(), "sample"] in mine.to_numpy()
        assert group.loc[group["fluctuation_percent"].idxmax(), "sample"] in mine.to_numpy()


def test_relative_difference():
    d = audit.relative_difference(
        np.array([1.001, np.inf, np.inf, 5.0, 0.0, np.nan, 1e-12]),
        np.array([1.0, np.inf, 7.0, np.inf, 0.0, np.nan, 0.0]),
    )
    np.testing.assert_allclose(d[0], 1e-3, rtol=1e-9)
    assert d[1] == 0 and np.isinf(d[2]) and np.isinf(d[3]) and d[4] == 0 and np.isnan(d[5]) and d[6] == 0


def _audited(fast_lost, exact_lost, fast_fluct=None, exact_fluct=None):
    n = len(fast_lost)
    fast_fluct = np.full(n, 1.0) if fast_fluct is None else fast_fluct
    exact_fluct = fast_fluct if exact_fluct is None else exact_fluct
    frame = pd.DataFrame({"profile_grade": 6, "bore_grade": 7, "sample": np.arange(n), "reason": "random"})
    for name in audit.COMPARED:
        frame[name] = 1.0
        frame[f"exact_{name}"] = 1.0
    frame["lost_motion_arcmin"], frame["exact_lost_motion_arcmin"] = fast_lost, exact_lost
    frame["fluctuation_percent"], frame["exact_fluctuation_percent"] = fast_fluct, exact_fluct
    return audit.compare(frame)


def test_two_tip_events_agree_on_fluctuation_and_nothing_else_is_forgiven():
    compared = _audited(
        np.array([1.0, 1.0, 1.0]),
        np.array([1.0, 1.0, 1.0]),
        fast_fluct=np.array([np.inf, 99.99, 4.0]),
        exact_fluct=np.array([99.9, np.inf, np.inf]),
    )
    assert compared["tip_event"].tolist() == [True, True, False]
    assert compared["disagrees"].tolist() == [False, False, True]


def test_one_disagreement_takes_the_exact_figures_and_is_reported(small):
    fast = np.full(100, 2.0)
    exact = fast.copy()
    exact[7] = 2.1  # 5 %: beyond the 0.1 % tolerance
    compared = _audited(fast, exact)
    record = audit.verdict(small, compared, "folder")
    assert record["disagreements"] == 1 and record["corrected"] == 1
    np.testing.assert_allclose(record["largest_relative_difference"]["lost_motion_arcmin"], 0.1 / 2.1)
    assert record["largest_at"]["lost_motion_arcmin"]["sample"] == 7
    fixes = audit.corrections(compared)
    assert fixes["corrected"].sum() == 1
    assert fixes.loc[fixes["sample"] == 7, "lost_motion_arcmin"].item() == 2.1


def test_a_systematic_disagreement_stops_with_what_to_do(small):
    fast = np.full(40, 2.0)
    exact = fast * 1.01
    with pytest.raises(AuditStopped, match="--solver exact") as stopped:
        audit.verdict(small, _audited(fast, exact), "/runs/small")
    assert "/runs/small" in str(stopped.value) and "40 of 40" in str(stopped.value)


class _Skewed:
    """A fast solver that reads lost motion ``factor`` too high on the samples ``which`` picks."""

    def __init__(self, solver, factor, which):
        self.solver, self.factor, self.which = solver, factor, which
        self.parallel = True
        self.profile_limit = solver.profile_limit

    def solve(self, profile, clearance, **kwargs):
        self.solver.parallel = self.parallel
        result = self.solver.solve(profile, clearance, **kwargs)
        wrong = self.which(result)
        result["lost_motion_arcmin"] = np.where(
            wrong, result["lost_motion_arcmin"] * self.factor, result["lost_motion_arcmin"]
        )
        return result


def _skew(monkeypatch, factor, which):
    solver_of = executors.solver_of
    monkeypatch.setattr(executors, "solver_of", lambda study: _Skewed(solver_of(study), factor, which))


def test_a_run_corrects_what_the_audit_finds_wrong(tmp_path, monkeypatch, small):
    # The fast path made 2 % too high near the limit only: every such sample is audited
    # (fewer than the cap), takes its exact figures, and the yield is the true one.
    reference = runner.run_study(small, tmp_path / "true")
    limit = small.limits.lost_motion_arcmin
    _skew(monkeypatch, 1.002, lambda r: np.abs(r["lost_motion_arcmin"] - limit) < 0.0015 * limit)
    skewed = runner.run_study(small, tmp_path / "skewed")
    record = json.loads((skewed.folder / "provenance.json").read_text())["audit"]
    assert record["disagreements"] >= 1 and record["corrected"] == record["disagreements"]
    samples = pd.read_parquet(skewed.folder / "samples.parquet")
    true = pd.read_parquet(reference.folder / "samples.parquet")
    assert samples["corrected"].sum() == record["disagreements"]
    fixed = samples["corrected"].to_numpy()
    # The corrected figures are the exact solver's; the true run's are its fast path's,
    # which agrees with the exact solver to ~1e-8 (the audit's largest difference).
    np.testing.assert_allclose(samples["lost_motion_arcmin"][fixed], true["lost_motion_arcmin"][fixed], rtol=1e-6)
    for mine, theirs in zip(skewed.summary["cells"], reference.summary["cells"], strict=True):
        assert mine["passed"] == theirs["passed"]


def test_a_run_that_disagrees_everywhere_stops_keeps_its_chunks_and_runs_exactly(tmp_path, monkeypatch, capsys):
    study_file = write_study(tmp_path, name="skewed.toml")
    _skew(monkeypatch, 1.01, lambda r: np.ones(len(r["lost_motion_arcmin"]), bool))
    out = tmp_path / "out"
    code = main(["run", str(study_file), "--out", str(out), "--samples", "100", "--quiet"])
    err = capsys.readouterr().err
    assert code == 3 and "--solver exact" in err and len(err.strip().splitlines()) == 1
    chunks = sorted((out / "small" / "chunks").glob("*.parquet"))
    assert len(chunks) == 2 and not (out / "small" / "provenance.json").exists()
    again = ["run", str(study_file), "--out", str(out), "--samples", "100", "--quiet", "--solver", "exact"]
    assert main(again) == 2  # the fast chunks are not discarded without a word
    assert "another run (solver fast → exact)" in capsys.readouterr().err
    assert main([*again, "--force"]) == 0
    provenance = json.loads((out / "small" / "provenance.json").read_text())
    assert provenance["audit"]["solver"] == "exact"
    samples = pd.read_parquet(out / "small" / "samples.parquet")
    assert samples["exact"].all()


def test_a_sample_the_exact_solver_cannot_solve_keeps_its_fast_figures(small, monkeypatch):
    from montecarlo.model import kinematics
    from montecarlo.model.envelope import SolverError

    real = kinematics.solve

    def fails_on_the_second(drive, profile, bore, **options):
        if any(np.array_equal(row, second) for row in profile):  # a batch holding it fails whole
            raise SolverError("a switch that does not settle")
        return real(drive, profile, bore, **options)

    rng = np.random.default_rng(2)
    profile = rng.uniform(0, 0.004, (3, small.drive.z1))
    bore = rng.uniform(0, 0.005, (3, small.drive.output.output_pins))
    second = profile[1]
    monkeypatch.setattr(kinematics, "solve", fails_on_the_second)
    exact = audit.solve_exactly(small, profile, bore)
    assert exact["solved"].tolist() == [True, False, True]
    assert np.isnan(exact["lost_motion_arcmin"][1]) and np.isfinite(exact["lost_motion_arcmin"][[0, 2]]).all()


def test_a_sample_the_exact_solver_cannot_solve_is_no_disagreement():
    # Its fast fluctuation ∞ against the exact solver's NaN: kept as it was, not "corrected".
    compared = _audited(np.full(3, 2.0), np.full(3, 2.0), fast_fluct=np.array([np.inf, 1.0, 1.0]))
    frame = compared.drop(columns=["tip_event", "disagrees"])
    frame["exact_fluctuation_percent"] = [np.nan, 1.0, 1.0]
    frame["exact_solved"] = [False, True, True]
    compared = audit.compare(frame)
    assert not compared["disagrees"].any()
    fixes = audit.corrections(compared)
    assert np.isinf(fixes["fluctuation_percent"].iloc[0]) and fixes["exact"].tolist() == [False, True, True]


def test_every_audited_sample_takes_the_exact_verdict_however_small_the_difference(small):
    # Fluctuation limit 3 %: fast 2.995 (passes), exact 3.005 (fails), 0.33 % apart, inside
    # the 0.5 % tolerance: no disagreement, but the verdict is the exact solver's.
    compared = _audited(np.full(2, 1.0), np.full(2, 1.0), fast_fluct=np.array([2.995, 1.0]),
                        exact_fluct=np.array([3.005, 1.0]))  # fmt: skip
    assert not compared["disagrees"].any()
    record = audit.verdict(small, compared, "folder")
    assert record["verdicts_changed"] == 1 and record["disagreements"] == 0
    assert audit.corrections(compared)["fluctuation_percent"].iloc[0] == 3.005
