"""The Monte Carlo engine: against the exact solver, yields and their intervals, determinism."""

import numpy as np
import pandas as pd
import pytest

from montecarlo.analysis.decisions import recommend
from montecarlo.fast.solver import FastSolver
from montecarlo.io.study import load_study
from montecarlo.mc.chunks import Chunk, fast_solver, plan, run_chunk
from montecarlo.mc.sampling import Distribution
from montecarlo.mc.yields import passes, summarise
from montecarlo.model.geometry import Drive
from montecarlo.model.kinematics import solve
from montecarlo.paper.reproduce import table1_drive
from studies import write_study


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    return load_study(write_study(tmp_path_factory.mktemp("study")))


@pytest.fixture(scope="module")
def small_solver(small):
    return fast_solver(small)


def test_worst_distribution_reproduces_the_uniform_exact_case(small, small_solver):
    worst = small.replace(profile_distribution=Distribution("worst"), bore_distribution=Distribution("worst"))
    frame, _ = run_chunk(worst, small_solver, Chunk(8, 7, 0, 1, 50))
    delta, bore = worst.zones(8, 7)
    exact = solve(worst.drive, [delta], [bore])
    for name in ("fluctuation_percent", "te_pp_arcsec", "lost_motion_arcmin", "phi0_rad", "dphi_rad"):
        np.testing.assert_allclose(frame[name], getattr(exact, name)[0], rtol=1e-6, err_msg=name)


def test_zero_width_zone_gives_yield_one(small, small_solver, monkeypatch):
    monkeypatch.setattr(type(small), "zones", lambda self, p, b: (0.0, 0.0))
    frame, _ = run_chunk(small, small_solver, Chunk(6, 7, 0, 1, 100))
    assert frame["passed"].all()
    assert summarise(small, frame)[0]["yield"] == 1.0


@pytest.mark.parametrize(
    ("drive", "zone", "bores"),
    [
        (Drive.from_module(9, 1.0, 0.3, 1.0), 0.0045, 0.0),  # small z1, IT6
        (table1_drive(43), 0.0125, 0.0105),  # the seed's Table 1 drive, IT6 / IT7
        (Drive.from_module(117, 1.0, 0.3, 1.0), 0.011, 0.0),  # large z1, IT6
    ],
)
def test_fast_path_matches_the_exact_solver(drive, zone, bores):
    rng = np.random.default_rng(21)
    profile = rng.uniform(0, zone, (8, drive.z1))
    clearance = rng.uniform(0, bores, (8, drive.output.output_pins)) if drive.output else None
    fast = FastSolver(drive, zone, angles_per_pitch=max(32, int(np.ceil(1024 / drive.ring_pins))))
    result = fast.solve(profile, clearance)
    exact = solve(drive, profile, clearance)
    # The accuracy: fluctuation within 0.5 %, lost motion within 0.1 %.
    np.testing.assert_allclose(result["fluctuation_percent"], exact.fluctuation_percent, rtol=5e-3)
    if drive.output:
        np.testing.assert_allclose(result["lost_motion_arcmin"], exact.lost_motion_arcmin, rtol=1e-3)
        np.testing.assert_allclose(result["dphi_rad"], exact.dphi_rad, rtol=1e-4)


def test_wilson_interval_covers_a_known_yield_at_its_rate(small):
    # A synthetic pass/fail with p = 0.9: over 400 seeds the 95 % interval should hold p
    # about 95 % of the time (binomial error of that rate over 400 runs: ±2.2 %).
    p, n, runs = 0.9, 200, 400
    rng = np.random.default_rng(5)
    covered = 0
    for _ in range(runs):
        passed = rng.random(n) < p
        frame = pd.DataFrame(
            {"profile_grade": 6, "bore_grade": 7, "sample": np.arange(n), "passed": passed, "exact": False,
             "fluctuation_percent": 1.0, "lost_motion_arcmin": 1.0, "te_pp_arcsec": 1.0}
        )  # fmt: skip
        cell = summarise(small, frame)[0]
        covered += cell["yield_ci_low"] <= p <= cell["yield_ci_high"]
    assert 0.95 - 3 * 0.011 <= covered / runs <= 0.95 + 3 * 0.011


def test_cheapest_combination_rule(small):
    def cell(pg, bg, cost, low):
        return {"profile_grade": pg, "bore_grade": bg, "cost": cost, "yield": low, "yield_ci_low": low,
                "yield_ci_high": low}  # fmt: skip

    target = small.limits.target_yield  # 0.5
    cells = [cell(6, 7, 3.0, 0.9), cell(8, 7, 2.0, 0.6), cell(9, 7, 1.0, 0.4)]
    chosen, reason = recommend(small, cells)
    assert (chosen["profile_grade"], reason) == (8, None)
    # A tie in cost goes to the higher lower bound, then to the coarser grades.
    tie = [cell(6, 7, 2.0, 0.7), cell(8, 7, 2.0, 0.6)]
    assert recommend(small, tie)[0]["profile_grade"] == 6
    tie = [cell(6, 7, 2.0, 0.6), cell(8, 7, 2.0, 0.6)]
    assert recommend(small, tie)[0]["profile_grade"] == 8
    none, why = recommend(small, [cell(9, 7, 1.0, target - 0.1)])
    assert none is None and "no combination" in why


def test_plan_covers_every_sample_once(small):
    chunks = plan(small.replace(samples=1234), chunk_samples=500)
    for pg in small.profile_grades:
        mine = [c for c in chunks if c.profile_grade == pg]
        assert sum(c.samples for c in mine) == 1234


def test_chunk_size_does_not_change_the_samples(small, small_solver):
    study = small.replace(samples=1000)
    one = run_chunk(study, small_solver, Chunk(6, 7, 0, 2, 1000))[0]
    halves = pd.concat(
        [
            run_chunk(study, small_solver, Chunk(6, 7, 0, 1, 500))[0],
            run_chunk(study, small_solver, Chunk(6, 7, 1, 1, 500))[0],
        ],
        ignore_index=True,
    )
    pd.testing.assert_frame_equal(one, halves)
    assert passes(study, one).dtype == bool


def test_batched_fast_solve_equals_one_solve(small, small_solver):
    from montecarlo.mc.chunks import SOLVE_BATCH, _solve_in_batches
    from montecarlo.mc.sampling import block_generator, draw_block

    pz, bz = small.zones(8, 7)
    count = SOLVE_BATCH + 40
    errors = draw_block(block_generator(5, 8, 7, 0), count, 25, 6, pz, bz, Distribution(), Distribution(), 0.3)
    whole = small_solver.solve(errors.profile, errors.bore)
    batched = _solve_in_batches(small_solver, errors.profile, errors.bore)
    for name in whole:
        np.testing.assert_array_equal(batched[name], whole[name], err_msg=name)


def _table1_samples(count, seed=3):
    drive = table1_drive(43)
    rng = np.random.default_rng(seed)
    return drive, rng.uniform(0, 0.02, (count, 43)), rng.uniform(0, 0.0105, (count, 8))


def test_threads_do_not_change_the_fast_path():
    drive, profile, clearance = _table1_samples(64)
    solver = FastSolver(drive, 0.02, bore_limit=0.0105)
    together = solver.solve(profile, clearance)
    solver.parallel = False
    alone = solver.solve(profile, clearance)
    for name in together:
        np.testing.assert_array_equal(alone[name], together[name], err_msg=name)


def test_bore_bounds_only_skip_bores_that_cannot_bind():
    # Bounds tabulated for the samples' clearances prune the bores; tabulated for a
    # smaller range they cannot be used, and every bore is evaluated everywhere.
    drive, profile, clearance = _table1_samples(64, seed=4)
    pruned = FastSolver(drive, 0.02, bore_limit=0.0105).solve(profile, clearance)
    everything = FastSolver(drive, 0.02, bore_limit=0.001)
    designed = drive.designed_bore_clearance
    everything._bores_range = (designed, clearance.max() + 1.0)  # tables for a range below the samples' clearances
    everything._bores = everything._bore_tables(designed, 0.001)
    full = everything.solve(profile, clearance)
    for name in ("lost_motion_arcmin", "phi0_rad", "dphi_rad"):
        np.testing.assert_allclose(pruned[name], full[name], rtol=1e-12, err_msg=name)


def test_lost_motion_is_over_one_input_turn():
    # A sample of the benchmark (seed 1, IT7/IT7, sample 1825) whose play peaks just
    # past 2π: the grid reaches half a step beyond the turn, and the fast path once
    # took its play there (1.04 % above the exact solver's).
    from montecarlo.bench import bench_study
    from montecarlo.mc.sampling import BLOCK, block_generator, draw_block

    study = bench_study(2500)
    pz, bz = study.zones(7, 7)
    errors = draw_block(block_generator(1, 7, 7, 1825 // BLOCK), BLOCK, 43, 8, pz, bz, Distribution(), Distribution())
    profile, bore = errors.profile[1825 % BLOCK][None], errors.bore[1825 % BLOCK][None]
    fast = fast_solver(study).solve(profile, bore)
    exact = solve(study.drive, profile, bore)
    np.testing.assert_allclose(fast["lost_motion_arcmin"], exact.lost_motion_arcmin, rtol=1e-4)


def _table1_sample(seed: int, profile_grade: int, bore_grade: int, sample: int):
    """Sample ``sample`` of a run of the Table 1 drive with a different error on every
    tooth and bore (uniform, tooth_to_tooth = 1), as ``montecarlo run`` draws it."""
    from montecarlo.bench import bench_study
    from montecarlo.mc.sampling import BLOCK, block_generator, draw_block

    study = bench_study(BLOCK)
    pz, bz = study.zones(profile_grade, bore_grade)
    generator = block_generator(seed, profile_grade, bore_grade, sample // BLOCK)
    errors = draw_block(generator, BLOCK, 43, 8, pz, bz, Distribution(), Distribution())
    return study, errors.profile[sample % BLOCK][None], errors.bore[sample % BLOCK][None]


@pytest.mark.parametrize(
    ("seed", "sample", "why"),
    [
        # Issue 12, seed 21, IT7/IT7: a third ring pin carries strictly inside one grid
        # step of the lead envelope; the golden section once interpolated only the two end
        # carriers there (0.95396 against the exact 0.95249 arcmin, 0.15 % high).
        (21, 5202, "hidden carrier"),
        # Issue 12, seed 11, IT7/IT7, a tip event (fluctuation 77 %): the carrier's contact
        # had just appeared at a lobe tip, where it goes like a square root of the input
        # angle; its quintic interpolant read 1.46175 against the exact 0.99228 arcmin.
        (11, 2880, "contact at a lobe tip"),
        # Issue 13, seed 5, IT7/IT7, a tip event (fluctuation 103 %): the outgoing pin's
        # rate at a lead switch is 2.8e9 (its contact is about to vanish at a lobe tip);
        # the switch's μ, extrapolated along that pin, read 4.30e-5 against 4.20e-5 rad,
        # and lost motion 0.56720 against the exact 0.56386 arcmin.
        (5, 867, "switch next to a lobe tip"),
    ],
)
def test_fast_lost_motion_of_the_samples_that_stopped_runs(seed, sample, why):
    study, profile, bore = _table1_sample(seed, 7, 7, sample)
    fast = fast_solver(study).solve(profile, bore)
    exact = solve(study.drive, profile, bore)
    assert not fast["exact"][0], why  # answered by the fast path itself, not its fallback
    # The run-time audit's tolerance for lost motion, 0.1 %; the fix gives ~1e-8.
    np.testing.assert_allclose(fast["lost_motion_arcmin"], exact.lost_motion_arcmin, rtol=1e-6, err_msg=why)


def test_fast_phi0_where_a_carrier_crosses_its_valley_root():
    # Found by the tip-event sweep (seed 5, IT7/IT7, sample 590): φ0 lies in the grid step
    # where the carrying pin passes the root of its valley on a lobe with almost no error;
    # λ there is |u|-like in the angle and the quintic interpolant put φ0 12 % high.
    study, profile, bore = _table1_sample(5, 7, 7, 590)
    fast = fast_solver(study).solve(profile, bore)
    exact = solve(study.drive, profile, bore)
    np.testing.assert_allclose(fast["phi0_rad"], exact.phi0_rad, rtol=1e-4)
    np.testing.assert_allclose(fast["dphi_rad"], exact.dphi_rad, rtol=1e-4)


def test_fast_path_agrees_with_the_exact_solver_on_tip_events():
    # 2,000 fully per-tooth samples of the Table 1 drive at IT7/IT7; about 3 % are tip
    # events (rigid fluctuation >= 50 %). On those, every figure must agree as on any other
    # sample: lost motion 0.1 % (the audit's tolerance), the fluctuation a tip event in both.
    from montecarlo.bench import bench_study
    from montecarlo.mc.sampling import BLOCK, block_generator, draw_block

    study = bench_study(2000)
    pz, bz = study.zones(7, 7)
    blocks = [draw_block(block_generator(3, 7, 7, b), BLOCK, 43, 8, pz, bz, Distribution(), Distribution())
              for b in range(4)]  # fmt: skip
    profile = np.concatenate([b.profile for b in blocks])
    bore = np.concatenate([b.bore for b in blocks])
    fast = fast_solver(study).solve(profile, bore)
    tip = np.flatnonzero(fast["fluctuation_percent"] >= 50.0)
    assert 20 <= tip.size <= 150  # about 3 %: the sweep measures something
    exact = solve(study.drive, profile[tip], bore[tip])
    assert np.all(exact.fluctuation_percent >= 50.0)
    np.testing.assert_allclose(fast["lost_motion_arcmin"][tip], exact.lost_motion_arcmin, rtol=1e-3)
    np.testing.assert_allclose(fast["te_pp_arcsec"][tip], exact.te_pp_arcsec, rtol=1e-6)
    np.testing.assert_allclose(fast["phi0_rad"][tip], exact.phi0_rad, rtol=1e-4)
    np.testing.assert_allclose(fast["dphi_rad"][tip], exact.dphi_rad, rtol=1e-4)
