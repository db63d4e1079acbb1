"""Analysis and decisions: fits, allowable tolerances, the cheapest grade, the quote."""

import math
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from montecarlo.analysis.allowable import allowable_bore, allowable_for_yield, allowable_profile
from montecarlo.analysis.contributions import contributions
from montecarlo.analysis.decisions import cost_per_conforming, one_off_quote, pareto, recommend, units_to_make
from montecarlo.analysis.surfaces import fit_backlash_surface, fit_fluctuation_model, fit_yield_model, uniform_grid
from montecarlo.analysis.views import stack_views
from montecarlo.cli import main
from montecarlo.errors import AnalysisError
from montecarlo.io.study import load_study
from montecarlo.mc.sampling import Distribution
from montecarlo.model.kinematics import solve
from montecarlo.model.tolerances import bore_zone, profile_zone
from montecarlo.paper.reproduce import paper_surface, table1_drive
from studies import SMALL, write_study

# --------------------------------------------------------------------------- fits


def _synthetic_surface(seed, a=1.15, b=-0.3, noise=2e-5):
    rng = np.random.default_rng(seed)
    d, dd = np.meshgrid([0.009, 0.0125, 0.02, 0.0315, 0.05], [0.0045, 0.0065, 0.0105, 0.0165, 0.026], indexing="ij")
    d, dd = d.ravel(), dd.ravel()
    y = a * dd + b * dd * d + rng.normal(0.0, noise, d.size)
    return pd.DataFrame({"profile_error_mm": d, "bore_error_mm": dd, "dphi_rad": y})


def test_surface_fit_recovers_known_coefficients_inside_its_intervals():
    fit = fit_backlash_surface(_synthetic_surface(1))
    for name, true in (("a", 1.15), ("b", -0.3)):
        c = fit.coefficients[name]
        assert c["ci_low"] <= true <= c["ci_high"], (name, c)
    assert fit.observations == 25


def test_surface_intervals_cover_at_about_their_rate():
    covered = 0
    trials = 300
    for seed in range(trials):
        c = fit_backlash_surface(_synthetic_surface(seed)).coefficients["a"]
        covered += c["ci_low"] <= 1.15 <= c["ci_high"]
    assert 0.91 <= covered / trials <= 0.99  # 95 %: ±3.7 standard errors of a binomial rate


def _frame(rows):
    return pd.DataFrame(rows, columns=["profile_error_mm", "bore_error_mm", "dphi_rad"])


def test_fit_of_the_printed_table13_is_the_one_model_md_gives(table13_dphi_z43):
    # Table 13 (z1 = 43) as printed: docs/model.md §9 gives its least-squares fit as
    # Δφ ≈ 1.150·Δd − 0.302·Δd·d, not the printed eq. 3 (1.1437, −0.7686).
    fit = fit_backlash_surface(_frame(table13_dphi_z43))
    assert fit.value("a") == pytest.approx(1.150, abs=0.0005)
    assert fit.value("b") == pytest.approx(-0.302, abs=0.0005)
    assert paper_surface(table1_drive(43)) == {"a": 1.1437, "b": -0.7686}
    assert paper_surface(table1_drive(50))["a"] == 1.3273


def test_fit_of_the_exact_grid_matches_the_fit_of_the_printed_table(table13_dphi_z43):
    drive = table1_drive(43)
    grid = uniform_grid(
        drive, [profile_zone(drive, g) for g in range(5, 10)], [bore_zone(drive, g) for g in range(5, 10)]
    )
    ours, printed = fit_backlash_surface(grid), fit_backlash_surface(_frame(table13_dphi_z43))
    assert ours.value("a") == pytest.approx(printed.value("a"), rel=1e-3)
    assert ours.coefficients["b"]["ci_low"] <= printed.value("b") <= ours.coefficients["b"]["ci_high"]
    assert ours.rsquared > 0.9999


def test_fluctuation_model_recovers_a_power_law():
    rng = np.random.default_rng(3)
    rows = []
    for m in (1.0, 2.0, 3.0):
        for z1 in (9, 25, 43):
            for delta in (0.005, 0.01, 0.02):
                f = math.exp(1.0) * delta**0.9 * m**-0.8 * z1**-0.5 * math.exp(rng.normal(0, 0.01))
                rows.append({"module_mm": m, "z1": z1, "profile_error_mm": delta, "fluctuation_percent": f})
    fit = fit_fluctuation_model(pd.DataFrame(rows))
    for name, true in (("p", 0.9), ("q", -0.8), ("r", -0.5)):
        assert fit.coefficients[name]["ci_low"] <= true <= fit.coefficients[name]["ci_high"]


def test_yield_model_recovers_a_logit_law():
    study = SimpleNamespace(
        zones=lambda p, b: (0.001 * p, 0.002 * b),
        drive=SimpleNamespace(output=object()),
        limits=SimpleNamespace(lost_motion_arcmin=1.0),
    )
    rng = np.random.default_rng(5)
    cells = []
    for p in range(1, 6):
        for b in range(1, 6):
            eta = -4.0 - 1.5 * math.log(0.001 * p) - 1.0 * math.log(0.002 * b) - 10.0
            n = 4000
            cells.append(
                {"profile_grade": p, "bore_grade": b, "samples": n, "passed": rng.binomial(n, 1 / (1 + math.exp(-eta)))}
            )
    model = fit_yield_model(cells, study)
    assert model.coefficients["ln_profile_zone"]["ci_low"] <= -1.5 <= model.coefficients["ln_profile_zone"]["ci_high"]
    assert model.coefficients["ln_bore_zone"]["ci_low"] <= -1.0 <= model.coefficients["ln_bore_zone"]["ci_high"]
    assert 0 < model.predict(0.0025, 0.005) < 1


def test_yield_model_says_why_it_cannot_fit_when_everything_passes():
    study = SimpleNamespace(zones=lambda p, b: (0.001 * p, 0.001), drive=SimpleNamespace(output=None), limits=None)
    cells = [{"profile_grade": p, "bore_grade": 7, "samples": 100, "passed": 100} for p in (5, 6, 7)]
    model = fit_yield_model(cells, study)
    assert model.note and "passed" in model.note
    with pytest.raises(AnalysisError):
        model.predict(0.001)


# --------------------------------------------------------------------------- allowable tolerances


@pytest.mark.parametrize("limit", [2.0, 4.0])
def test_allowable_bore_meets_its_limit_and_one_grade_coarser_does_not(limit):
    drive = table1_drive(43)
    d = profile_zone(drive, 6)
    answer = allowable_bore(drive, d, lost_motion_arcmin=limit)
    back = solve(drive, d, answer.allowable_mm).lost_motion_arcmin[0]
    assert back == pytest.approx(limit, rel=0.01)
    assert answer.estimate_mm == pytest.approx(answer.allowable_mm, rel=0.05)  # the surface is a good first guess
    assert solve(drive, d, bore_zone(drive, answer.grade)).lost_motion_arcmin[0] <= limit
    assert solve(drive, d, bore_zone(drive, answer.grade + 1)).lost_motion_arcmin[0] > limit


def test_allowable_bore_for_a_dphi_limit():
    drive = table1_drive(43)
    answer = allowable_bore(drive, 0.009, dphi_rad=0.01)
    assert solve(drive, 0.009, answer.allowable_mm).dphi_rad[0] == pytest.approx(0.01, rel=0.01)
    assert answer.grade == 6  # Table 13: IT6 (6.5 µm) gives 0.0075 rad, IT7 (10.5 µm) 0.0121 rad


def test_allowable_bore_refuses_a_limit_the_profile_alone_breaks():
    with pytest.raises(AnalysisError, match="alone gives"):
        allowable_bore(table1_drive(43), profile_zone(table1_drive(43), 9), lost_motion_arcmin=1.0)


def test_allowable_profile_meets_its_limit_and_one_grade_coarser_does_not():
    drive = table1_drive(43)
    answer = allowable_profile(drive, 0.2)
    assert solve(drive, answer.allowable_mm).fluctuation_percent[0] == pytest.approx(0.2, rel=0.01)
    assert solve(drive, profile_zone(drive, answer.grade)).fluctuation_percent[0] <= 0.2
    assert solve(drive, profile_zone(drive, answer.grade + 1)).fluctuation_percent[0] > 0.2


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return load_study(write_study(tmp_path_factory.mktemp("study")))


def test_allowable_for_yield_with_worst_errors_is_the_uniform_allowable(small):
    # With every feature at its zone limit the yield is 0 or 1, so the allowable zone for
    # any yield target is the uniform worst case's.
    worst = small.replace(profile_distribution=Distribution("worst"), bore_distribution=Distribution("worst"))
    answer = allowable_for_yield(worst, "bore", profile_grade=6, samples=60)
    uniform = allowable_bore(small.drive, profile_zone(small.drive, 6), lost_motion_arcmin=4.0)
    assert answer.allowable_mm == pytest.approx(uniform.allowable_mm, rel=0.01)
    assert answer.grade == uniform.grade


def test_allowable_for_yield_grade_passes_and_one_coarser_fails(small):
    answer = allowable_for_yield(small, "bore", profile_grade=6, samples=100)
    assert answer.grade_value >= small.limits.target_yield > answer.coarser_value
    check = answer.details["exact_check"]
    assert check["largest_relative_difference"]["lost_motion_arcmin"] < 1e-3


# --------------------------------------------------------------------------- decisions


def _cell(p, b, cost, low, y=None):
    return {
        "profile_grade": p,
        "bore_grade": b,
        "cost": cost,
        "yield_ci_low": low,
        "yield": y or low + 0.02,
        "yield_ci_high": min(1.0, low + 0.04),
    }


LIMITS = SimpleNamespace(limits=SimpleNamespace(target_yield=0.9, confidence=0.95))


def test_cheapest_feasible_combination_is_chosen():
    cells = [_cell(5, 5, 8.0, 0.99), _cell(6, 6, 5.0, 0.95), _cell(7, 7, 3.0, 0.85), _cell(6, 7, 4.0, 0.91)]
    chosen, reason = recommend(LIMITS, cells)
    assert (chosen["profile_grade"], chosen["bore_grade"]) == (6, 7) and reason is None


def test_cost_ties_go_to_the_higher_lower_bound_then_to_coarser_grades():
    chosen, _ = recommend(LIMITS, [_cell(6, 7, 4.0, 0.91), _cell(7, 6, 4.0, 0.95)])
    assert (chosen["profile_grade"], chosen["bore_grade"]) == (7, 6)
    chosen, _ = recommend(LIMITS, [_cell(6, 7, 4.0, 0.95), _cell(7, 6, 4.0, 0.95)])
    assert (chosen["profile_grade"], chosen["bore_grade"]) == (7, 6)


def test_no_feasible_combination_says_which_came_closest():
    chosen, reason = recommend(LIMITS, [_cell(5, 5, 8.0, 0.8), _cell(6, 6, 5.0, 0.7)])
    assert chosen is None and "IT5/IT5" in reason and "80.0%" in reason


def test_pareto_set_and_cost_per_conforming_unit():
    cells = [_cell(5, 5, 8.0, 0.99), _cell(6, 6, 5.0, 0.95), _cell(7, 7, 3.0, 0.85), _cell(6, 7, 6.0, 0.90)]
    front = pareto(cells)
    assert [(c["profile_grade"], c["bore_grade"]) for c in front] == [(7, 7), (6, 6), (5, 5)]
    assert cost_per_conforming({"cost": 3.0, "yield": 0.75}) == 4.0
    assert cost_per_conforming({"cost": 3.0, "yield": 0.0}) == math.inf


def test_units_to_make_is_the_geometric_quantile():
    assert units_to_make(0.5, 0.9) == 4  # P(N ≤ 3) = 0.875 < 0.9 ≤ P(N ≤ 4) = 0.9375
    assert units_to_make(1.0, 0.9) == 1
    assert units_to_make(0.0, 0.9) == math.inf
    for p in (0.3, 0.77, 0.95):
        n = units_to_make(p, 0.9)
        assert 1 - (1 - p) ** n >= 0.9 > 1 - (1 - p) ** (n - 1)


def test_one_off_quote_uses_the_lower_bound():
    quote = one_off_quote({"profile_grade": 7, "bore_grade": 7, "cost": 4.0, "yield": 0.8, "yield_ci_low": 0.5})
    assert quote["expected_units"] == pytest.approx(1.25)
    assert quote["units_at_risk"] == 4 and quote["quoted_cost"] == 16.0


def test_stack_views_worst_case_is_the_exact_uniform_case(small):
    views = stack_views(small, 8, 7)
    delta, bore = small.zones(8, 7)
    exact = solve(small.drive, delta, bore)
    assert views["worst_case"]["lost_motion_arcmin"] == pytest.approx(exact.lost_motion_arcmin[0])
    assert views["rss"]["lost_motion_arcmin"] <= views["worst_case"]["lost_motion_arcmin"] * (1 + 1e-9)


def test_contributions_find_the_feature_that_matters():
    rng = np.random.default_rng(0)
    rows = [
        {"profile_grade": p, "bore_grade": b, "lost_motion_arcmin": p + 0.01 * b + rng.normal(0, 0.05)}
        for p in (5, 6, 7)
        for b in (5, 6, 7)
        for _ in range(50)
    ]
    shares = contributions(pd.DataFrame(rows), "lost_motion_arcmin")["shares"]
    assert shares["profile"] > 0.95 and shares["bore"] < 0.01
    assert sum(shares.values()) == pytest.approx(1.0)


# --------------------------------------------------------------------------- the command


def test_allowable_command_prints_the_answer(tmp_path, capsys):
    study = write_study(tmp_path)
    assert main(["allowable", "--study", str(study), "--profile-grade", "6", "--lost-motion-arcmin", "4"]) == 0
    out = capsys.readouterr().out
    assert "coarsest grade: IT" in out and "exact solver" in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--lost-motion-arcmin", "4"], "needs the profile"),
        (["--profile-grade", "6"], "give a limit"),
        (["--profile-grade", "6", "--lost-motion-arcmin", "-1"], "must be a finite number"),
        (["--profile-grade", "6", "--lost-motion-arcmin", "4", "--dphi-rad", "0.01"], "not both"),
        (["--profile-grade", "9", "--lost-motion-arcmin", "0.1"], "alone gives"),
    ],
)
def test_allowable_command_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    study = write_study(tmp_path)
    try:
        code = main(["allowable", "--study", str(study), *args])
    except SystemExit as exit:  # argparse's own refusals
        code = exit.code
    assert code == 2
    captured = capsys.readouterr()
    assert message in captured.err and len(captured.err.strip().splitlines()) == 1
    assert captured.out == ""  # not the study's title either: only the refusal


def test_worst_case_search_beats_the_uniform_case_and_its_start(small):
    from montecarlo.analysis.worst import worst_case_search
    from montecarlo.mc.sampling import block_generator, draw_block

    pz, bz = small.zones(8, 7)
    start = draw_block(block_generator(1, 8, 7, 0), 1, 25, 6, pz, bz, Distribution(), Distribution(), 1.0)
    start_value = solve(small.drive, start.profile, start.bore).fluctuation_percent[0]
    found = worst_case_search(small, 8, 7, starts=[(start.profile[0], start.bore[0], 0)], steps=3)
    f = found["fluctuation_percent"]
    assert f["search"] >= max(f["uniform"], start_value) * (1 - 1e-4)
    assert f["search"] > 2 * f["uniform"]  # per-tooth patterns are far worse than the paper's uniform case
    exact = solve(small.drive, np.array(f["profile_error_mm"])[None, :]).fluctuation_percent[0]
    assert exact == pytest.approx(f["search"])
    assert max(f["profile_error_mm"]) <= pz * (1 + 1e-12)
    lm = found["lost_motion_arcmin"]
    assert lm["search"] >= lm["uniform"] * (1 - 1e-6)


def test_fluctuation_model_of_the_exact_grid_depends_on_delta_over_m():
    # Scaling a drive and its error by the same factor leaves the fluctuation unchanged,
    # so the fitted exponents of δ and m must be opposite.
    from montecarlo.analysis.surfaces import fluctuation_grid

    fit = fit_fluctuation_model(fluctuation_grid(modules=(1.0, 2.0), tooth_counts=(9, 25, 43)))
    p, q = fit.coefficients["p"], fit.coefficients["q"]
    assert p["value"] + q["value"] == pytest.approx(0.0, abs=0.02)
    assert fit.rsquared > 0.99


def test_capability_counts_ppm_beyond_the_limit_and_the_percentile_ppk():
    from montecarlo.mc.yields import capability

    values = np.linspace(0.0, 2.0, 10_001)  # uniform on [0, 2]
    figures = capability(values, 1.8)
    assert figures["beyond_ppm"] == pytest.approx(0.1e6, rel=1e-3)
    # ISO 22514-2 percentile form: (USL − X50) / (X99.865 − X50) = 0.8 / 0.9973
    assert figures["ppk"] == pytest.approx(0.8 / (2 * 0.99865 - 1.0), rel=1e-3)
    stops = capability(np.array([0.1, 0.2, np.inf]), 1.0)  # a drive that stops reads ∞
    assert stops["ppk"] == 0.0 and stops["beyond_ppm"] == pytest.approx(1e6 / 3)
    unsolved = capability(np.array([0.5, 0.5, np.nan, np.nan]), 1.0)  # fails, as in the yield
    assert unsolved["beyond_ppm"] == pytest.approx(0.5e6) and unsolved["ppk"] == 0.0


def test_samples_to_decide_follow_the_binomial_error():
    from statsmodels.stats.proportion import proportion_confint

    from montecarlo.mc.yields import samples_to_decide

    # The fewest samples whose Wilson interval at the yield seen clears the target.
    n = samples_to_decide(0.92, 500, 0.90, 0.95)
    assert proportion_confint(0.92 * n, n, alpha=0.05, method="wilson")[0] >= 0.90
    assert proportion_confint(0.92 * (n - 1), n - 1, alpha=0.05, method="wilson")[0] < 0.90
    assert 600 < n < 900  # the normal approximation's z² p(1 − p)/(p − target)² is 707
    assert samples_to_decide(0.90, 500, 0.90, 0.95) is None
    assert samples_to_decide(0.5, 5000, 0.9, 0.95) == 5000  # decided already
    # Near a yield of 1 Wilson's interval is wider than the normal one: 500 of 500 passing
    # do not decide a target of 99.5 %, and the answer must be more than 500 (review).
    assert samples_to_decide(1.0, 500, 0.995, 0.95) > 700
    # Sobol' replicates: the half-width shrinks like 1/sqrt(n).
    assert samples_to_decide(0.92, 1000, 0.90, 0.95, half_width=0.04) == 4000


def test_an_undecided_study_says_how_many_samples_would_decide_it(small):
    from montecarlo.analysis.decisions import borderline

    target = small.limits.target_yield
    cells = [
        {"profile_grade": 8, "bore_grade": 7, "cost": 1.0, "yield": target + 0.01, "yield_ci_low": target - 0.03,
         "yield_ci_high": target + 0.04, "samples": 300, "decided": False, "samples_to_decide": 3000},
        {"profile_grade": 6, "bore_grade": 7, "cost": 3.0, "yield": target - 0.2, "yield_ci_low": target - 0.25,
         "yield_ci_high": target - 0.15, "samples": 300, "decided": True},
    ]  # fmt: skip
    chosen, reason = recommend(small, cells)
    assert chosen is None and "3,000 samples" in reason and "IT8/IT7 is undecided" in reason
    assert [b["profile_grade"] for b in borderline(small, cells, None)] == [8]


@pytest.mark.parametrize(("share", "silent"), [(0.0, "tooth-to-tooth part"), (1.0, "common profile part")])
def test_sobol_shares_follow_the_features_that_vary(tmp_path, share, silent):
    # Issue 17: which tolerance to pay for. With tooth_to_tooth = 0 every tooth has the
    # disc's common error (the tooth-to-tooth part does not vary); with 1 none is common.
    from montecarlo.analysis.contributions import sobol_contributions
    from montecarlo.io.study import load_study
    from montecarlo.mc.chunks import fast_solver

    study = load_study(write_study(tmp_path, SMALL.replace("tooth_to_tooth = 0.3", f"tooth_to_tooth = {share}")))
    result = sobol_contributions(study, 6, 7, fast_solver(study), base=512)
    lost_motion = result["metrics"]["lost_motion_arcmin"]
    assert abs(lost_motion[silent]["total"]) < 0.02 and abs(lost_motion[silent]["first"]) < 0.05
    loud = "common profile part" if silent != "common profile part" else "tooth-to-tooth part"
    assert lost_motion[loud]["total"] + lost_motion["bores"]["total"] > 0.9  # the rest is theirs
    assert result["evaluations"] == 512 * (3 + 2)


def test_a_sobol_cell_whose_replicates_all_pass_keeps_a_binomial_interval():
    # Review: every block passing gave a replicate spread of 0 and an interval [1, 1].
    import pandas as pd

    from montecarlo.mc.yields import _replicate_interval

    group = pd.DataFrame({"sample": np.arange(1000), "passed": np.ones(1000, bool)})
    interval = _replicate_interval(group, 0.05)
    assert interval["yield_ci_high"] == 1.0 and 0.99 < interval["yield_ci_low"] < 0.997  # Wilson: 99.62 %


def test_the_answer_line_survives_a_borderline_cell_that_no_sample_count_decides(capsys):
    # Review: a borderline yield equal to its target has no samples_to_decide (None); the
    # answer line formatted it and crashed after the run was written.
    from pathlib import Path
    from types import SimpleNamespace

    from montecarlo.cli import _say_answer

    chosen = {"profile_grade": 7, "bore_grade": 7, "cost": 4.0, "yield": 0.95, "yield_ci_low": 0.93}
    open_ = {"profile_grade": 7, "bore_grade": 8, "cost": 3.4, "yield": 0.9, "yield_ci_low": 0.87,
             "yield_ci_high": 0.93, "samples_to_decide": None}  # fmt: skip
    result = SimpleNamespace(summary={"recommended": chosen, "borderline": [open_]}, folder=Path("r"))
    assert _say_answer(SimpleNamespace(name="s"), result) == 0
    assert "many more samples" in capsys.readouterr().out
