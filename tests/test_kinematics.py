"""The exact solver against the seed's tables, analytic results and its own invariants."""

import numpy as np
import pytest
from scipy.optimize import brentq

from montecarlo.model.envelope import actual_curve, tooth_envelope
from montecarlo.model.geometry import Drive
from montecarlo.model.kinematics import ARCMIN_PER_RAD, solve
from montecarlo.paper.reproduce import table1_drive


def fluctuation_cells(rows):
    by_drive = {}
    for module, z1, grade, error, published in rows:
        by_drive.setdefault((module, z1), []).append((grade, error, published))
    return by_drive


# Tolerance 1 % (issue 2): the paper printed six digits but computed on a grid of its
# own; the model specification reports 0.4 % for an independent implementation. One cell (m = 1,
# z1 = 43, IT5) is 0.5 % off here, and the paper contradicts itself there: it is the
# same drive, scaled by 2, as Table 10's m = 2, z1 = 43, IT6 cell (δ/m equal), whose
# printed value 0.119128 this solver reproduces to all six digits for both.
FLUCTUATION_REL = 0.01


@pytest.mark.parametrize("table", ["table9_fluctuation_m1", "table10_fluctuation_m2"])
def test_tables_9_10_fluctuation(table, request):
    for (module, z1), cells in fluctuation_cells(request.getfixturevalue(table)).items():
        drive = Drive.from_module(z1, module, 0.3, 1.0)
        errors = np.array([error for _, error, _ in cells])
        published = np.array([value for _, _, value in cells])
        computed = solve(drive, errors).fluctuation_percent
        np.testing.assert_allclose(computed, published, rtol=FLUCTUATION_REL, err_msg=f"m={module} z1={z1}")


def test_scaled_drives_have_equal_fluctuation():
    # Fluctuation is dimensionless: scaling every length by 2 leaves it unchanged.
    small = solve(Drive.from_module(43, 1.0, 0.3, 1.0), [0.0055]).fluctuation_percent
    large = solve(Drive.from_module(43, 2.0, 0.3, 1.0), [0.011]).fluctuation_percent
    assert small == pytest.approx(large, rel=1e-9)
    assert large == pytest.approx(0.119128, rel=5e-6)  # Table 10, m = 2, z1 = 43, IT6


def test_table13_dphi_z43(table13_dphi_z43):
    # Tolerance 0.05 % (issue 2); the printed values have four significant digits,
    # a rounding of up to 0.01 %.
    profile, bore, published = (np.array(column) for column in zip(*table13_dphi_z43, strict=True))
    computed = solve(table1_drive(43), profile, bore).dphi_rad
    np.testing.assert_allclose(computed, published, rtol=5e-4)


def test_phi0_is_about_delta_over_e():
    # docs/model.md §5.3: φ0 ≈ δ/e, 0.0080 rad for δ = 0.009 and 0.0445 rad for δ = 0.05.
    phi0 = solve(table1_drive(43), [0.009, 0.05], [0.0045, 0.0045]).phi0_rad
    np.testing.assert_allclose(phi0, [0.0080, 0.0445], atol=5e-5)


def test_zero_error_gives_zero_fluctuation_and_backlash():
    for drive in (table1_drive(43), Drive.from_module(9, 1.0, 0.3, 1.0)):
        s = solve(drive, [0.0], [0.0] if drive.output else None)
        # With no error every pin ties at λ = 0 and any may be picked, also one at a lobe
        # root where dθ/dφ1 is a 0/0 quotient: round-off of 1e-9 relative is left.
        assert s.fluctuation_percent[0] < 1e-6
        assert s.te_pp_arcsec[0] < 1e-6
        if drive.output:
            assert s.phi0_rad[0] == 0 and s.dphi_rad[0] == 0
            assert s.lost_motion_arcmin[0] < 1e-8


def test_uniform_offset_lost_motion_first_order():
    # docs/model.md §5.3: 2δ/(e·z1) to first order, 1.279 arcmin for δ = 0.009 mm on Table 1's
    # drive with no bore clearance; 1.2818 arcmin exactly (the independent solver of
    # docs/model.md §5.3, printed to 4 decimals).
    drive = table1_drive(43)
    first_order = 2 * 0.009 / (1.125 * 43) * ARCMIN_PER_RAD
    assert first_order == pytest.approx(1.279, abs=5e-4)
    exact = solve(drive, [0.009], [0.0]).lost_motion_arcmin[0]
    assert exact == pytest.approx(1.2818, abs=5e-5)
    # The 0.2 % between them is not a second-order term but the discrete pins (the best
    # lever arm is a little short of z1·e): lost motion stays proportional to δ.
    tiny = solve(drive, [1e-4], [0.0]).lost_motion_arcmin[0]
    assert tiny / 1e-4 == pytest.approx(exact / 0.009, rel=1e-3)


def test_bore_clearance_adds_bore_play():
    drive = table1_drive(43)
    teeth_only, with_bores = solve(drive, [0.009, 0.009], [0.0, 0.0105]).lost_motion_arcmin
    assert with_bores > teeth_only
    # A radial clearance c lets the output turn by about ±c/(D/2 · sin) on top: order c/20 mm.
    assert (with_bores - teeth_only) / ARCMIN_PER_RAD == pytest.approx(2 * 0.0105 / 40 / 0.924, rel=0.15)


def _random_errors(drive, scale, cases, seed):
    return np.random.default_rng(seed).uniform(0.0, scale, (cases, drive.z1))


def test_rotating_errors_by_one_tooth_leaves_the_turn_maximum():
    drive = Drive.from_module(25, 2.0, 0.3, 1.0)
    errors = _random_errors(drive, 0.0125, 2, seed=3)
    a = solve(drive, errors)
    b = solve(drive, np.roll(errors, 1, axis=1))
    np.testing.assert_allclose(b.fluctuation_percent, a.fluctuation_percent, rtol=1e-9)
    np.testing.assert_allclose(b.te_pp_arcsec, a.te_pp_arcsec, rtol=1e-9)


def test_one_turn_and_z1_turns_give_the_same_maximum():
    drive = Drive.from_module(9, 1.0, 0.3, 1.0)
    errors = _random_errors(drive, 0.0125, 3, seed=4)
    one = solve(drive, errors, turns=1)
    all_turns = solve(drive, errors, turns=drive.z1)
    np.testing.assert_allclose(all_turns.fluctuation_percent, one.fluctuation_percent, rtol=1e-9)
    np.testing.assert_allclose(all_turns.te_pp_arcsec, one.te_pp_arcsec, rtol=1e-9)


def test_uniform_cycle_is_one_pin_pitch():
    # A uniform error is solved over 2π/N only; the same error solved as per-tooth
    # errors (one lobe off by 1e-13 mm) over a whole turn must agree.
    drive = table1_drive(43)
    uniform = solve(drive, [0.0125], [0.0065])
    nudged = np.full((1, 43), 0.0125)
    nudged[0, 5] += 1e-13
    turn = solve(drive, nudged, [0.0065], angles_per_pitch=24)
    for name in ("fluctuation_percent", "te_pp_arcsec", "phi0_rad", "dphi_rad", "lost_motion_arcmin"):
        np.testing.assert_allclose(getattr(turn, name), getattr(uniform, name), rtol=1e-6, err_msg=name)


def test_vectorised_cases_equal_the_loop():
    drive = table1_drive(43)
    profile = np.array([0.009, 0.02, 0.05])
    bore = np.array([0.0045, 0.0, 0.026])
    together = solve(drive, profile, bore)
    for i in range(3):
        alone = solve(drive, profile[i : i + 1], bore[i : i + 1])
        for name in ("fluctuation_percent", "te_pp_arcsec", "phi0_rad", "dphi_rad", "lost_motion_arcmin"):
            assert getattr(alone, name)[0] == pytest.approx(getattr(together, name)[i], rel=1e-12, abs=1e-15)


@pytest.mark.parametrize(
    ("drive", "profile", "bore"),
    [
        (Drive.from_module(9, 1.0, 0.3, 1.0), 0.011, None),
        (table1_drive(43), 0.02, 0.0105),
        (Drive.from_module(117, 2.0, 0.3, 1.0), 0.036, None),
        (Drive.from_module(9, 1.0, 0.3, 1.0), "random", None),
        (table1_drive(50), "random", 0.0065),
    ],
)
def test_resolution_study_converged(drive, profile, bore):
    # Switches are solved exactly and extrema refined, so the grid only has to separate
    # them: the default 48 points per pitch agrees with 192 to 1e-4 relative.
    errors = _random_errors(drive, 0.0125, 1, seed=7) if profile == "random" else [profile]
    coarse = solve(drive, errors, None if bore is None else [bore])
    fine = solve(drive, errors, None if bore is None else [bore], angles_per_pitch=192)
    for name in ("fluctuation_percent", "te_pp_arcsec", "phi0_rad", "dphi_rad", "lost_motion_arcmin"):
        np.testing.assert_allclose(getattr(coarse, name), getattr(fine, name), rtol=1e-4, err_msg=name)


def _independent_gaps(drive, delta, input_angle, disc_angle):
    """Radial gap of every ring pin outside the actual pin-centre curve [mm], by brentq.

    Found without the solver's contact search: for each pin centre in the disc frame,
    the curve point at the same polar angle (the curve's polar angle rises with θ).
    """
    n, z1 = drive.ring_pins, drive.z1
    centre = drive.eccentricity * np.exp(1j * input_angle)
    gaps = []
    for k in range(n):
        q = np.exp(-1j * disc_angle) * (drive.pin_circle_radius * np.exp(2j * np.pi * k / n) - centre)
        target = np.angle(q) % (2 * np.pi)

        def polar(theta, lobe, target=target):
            g, _ = actual_curve(drive, np.array(theta), delta[lobe % z1])
            return np.unwrap([target, np.angle(g) % (2 * np.pi)])[1]

        # The lobe whose polar range holds the target: start from the nominal relation.
        for lobe in range(z1):
            lo, hi = 2 * np.pi * lobe / z1, 2 * np.pi * (lobe + 1) / z1
            a, b = polar(lo, lobe) - target, polar(hi, lobe) - target
            if a <= 0 <= b or (a <= 0 and b < a):  # b < a: wrapped past 2π
                theta = brentq(lambda t, j=lobe, aim=target: polar(t, j) - aim, lo, hi, xtol=1e-15)
                g, _ = actual_curve(drive, np.array(theta), delta[lobe])
                gaps.append(abs(q) - abs(g))
                break
    return np.array(gaps)


@pytest.mark.parametrize("seed", [0, 1])
def test_driven_disc_touches_one_pin_and_no_pin_penetrates(seed):
    drive = Drive.from_module(9, 1.0, 0.3, 1.0)
    delta = _random_errors(drive, 0.0125, 1, seed=seed)
    angles = np.random.default_rng(seed).uniform(0, 2 * np.pi, 5)
    envelope = tooth_envelope(drive, angles, delta, +1)
    for phi1, lag in zip(angles, envelope.rotation[0], strict=True):
        gaps = _independent_gaps(drive, delta[0], phi1, lag - phi1 / drive.z1)
        assert gaps.min() == pytest.approx(0.0, abs=1e-11)  # the carrying pin touches
        assert np.count_nonzero(gaps < 1e-9) == 1  # and it is the only one


def test_ratio_is_the_derivative_of_the_motion():
    drive = table1_drive(43)
    delta = _random_errors(drive, 0.02, 1, seed=9)
    phi = np.array([0.3, 1.7, 4.0])
    h = 1e-6
    at = tooth_envelope(drive, phi, delta, +1)
    plus = tooth_envelope(drive, phi + h, delta, +1)
    minus = tooth_envelope(drive, phi - h, delta, +1)
    same = (plus.pin == at.pin) & (minus.pin == at.pin)  # away from a switch
    assert same.any()
    numeric = (plus.rotation - minus.rotation) / (2 * h)
    np.testing.assert_allclose(at.rate[same], numeric[same], atol=1e-7)


def test_switches_give_both_one_sided_ratios():
    drive = Drive.from_module(9, 1.0, 0.3, 1.0)
    s = solve(drive, [0.011])
    on_grid = 100 * np.abs(s.ratio - 1).max()
    assert s.fluctuation_percent[0] >= on_grid
    # The ratio jumps where the carrying pin changes: the grid sees several pins.
    assert np.unique(s.carrying_pin).size >= 2


def test_bad_errors_are_refused():
    drive = Drive.from_module(9, 1.0, 0.3, 1.0)
    with pytest.raises(ValueError, match="half the eccentricity"):
        solve(drive, [0.2])
    with pytest.raises(ValueError, match="non-negative"):
        solve(drive, [-0.001])
    with pytest.raises(ValueError, match="shape"):
        solve(drive, np.zeros((1, 8)))


# Two z1 = 9 discs (m = 1) drawn uniformly in [0, 12.5] µm, each with one lobe of almost
# no error: there the disc's angle jumps when that lobe's tip meets a pin.
TIP_IMPACT = np.array(
    [
        [8.495057890e-03, 5.026600600e-03, 7.843477160e-03, 4.597555430e-03, 1.462967490e-03,
         4.709744300e-06, 1.042662100e-02, 1.033398490e-02, 1.627069500e-03],
        [6.025161670e-03, 8.913846930e-03, 7.187048660e-03, 1.058595790e-02, 6.807944130e-03,
         1.289190970e-05, 3.047473140e-04, 3.245094730e-03, 4.002985540e-03],
    ]
)  # fmt: skip


def test_tip_impacts_are_found_at_any_resolution():
    drive = Drive.from_module(9, 1.0, 0.3, 1.0)
    results = [solve(drive, TIP_IMPACT, angles_per_pitch=app) for app in (12, 24, 48)]
    for r in results[1:]:
        np.testing.assert_allclose(r.fluctuation_percent, results[0].fluctuation_percent, rtol=1e-6)
        np.testing.assert_allclose(r.te_pp_arcsec, results[0].te_pp_arcsec, rtol=1e-6)
    # At the jump the incoming contact's rate is infinite: the one-sided ratio is 0
    # (|i/i0 − 1| = 1) or, where the disc then turns back, unbounded.
    assert np.all(results[0].fluctuation_percent >= 100.0 - 1e-3)
    assert np.isinf(results[0].fluctuation_percent[0])


def _bench_sample(seed, profile_grade, bore_grade, sample):
    """A fully per-tooth sample of the Table 1 drive, as a run draws it."""
    from montecarlo.bench import bench_study
    from montecarlo.mc.sampling import BLOCK, Distribution, block_generator, draw_block

    study = bench_study(BLOCK)
    pz, bz = study.zones(profile_grade, bore_grade)
    generator = block_generator(seed, profile_grade, bore_grade, sample // BLOCK)
    errors = draw_block(generator, BLOCK, 43, 8, pz, bz, Distribution(), Distribution())
    return study.drive, errors.profile[sample % BLOCK][None], errors.bore[sample % BLOCK][None]


def _dense_play(drive, profile, bore, count):
    """Lost motion [arcmin] from the exact envelopes on ``count`` angles over the turn."""
    from montecarlo.model.mechanism import output_range

    phi = np.linspace(0.0, 2 * np.pi, count + 1)[None, :]
    clearance = bore + drive.designed_bore_clearance
    lag = -phi / drive.z1 + tooth_envelope(drive, phi, profile, +1).rotation
    lead = -phi / drive.z1 + tooth_envelope(drive, phi, profile, -1).rotation
    play = output_range(drive, phi, lag, clearance, +1) - output_range(drive, phi, lead, clearance, -1)
    return play.max() * ARCMIN_PER_RAD


def test_lost_motion_refines_a_narrow_peak_that_is_not_the_highest_grid_point():
    # Seed 1, IT7/IT7, sample 2278: the highest grid point's peak is 1.308031 arcmin, a
    # narrower peak elsewhere reaches 1.308929; refining only the best grid point missed it.
    drive, profile, bore = _bench_sample(1, 7, 7, 2278)
    exact = solve(drive, profile, bore).lost_motion_arcmin[0]
    dense = _dense_play(drive, profile, bore, 100_000)  # a scan: it can only fall short of the peak
    assert dense <= exact * (1 + 1e-9)
    assert exact - dense < 2e-5  # 100,000 points: within 1.5e-5 arcmin of a kink peak
    assert exact > 1.3089


# Seed 7, IT8 profile / IT7 bores, tooth-to-tooth 0.3 (a common and a per-tooth part),
# sample 99 of block 0: the peak of the play is where the bores that bind change (bore 3's
# range all but closes), with sides as steep as a square root; it stands 0.07 arcmin above
# both grid points either side, and refining grid maxima alone read 3.5951 arcmin.
KINK_PROFILE = np.array(
    [0.028230927141259448, 0.02456981926641631, 0.026760321276369528, 0.02490891579026771, 0.026529246930389078,
     0.027792015314369034, 0.020328229416916734, 0.02061020641819032, 0.023074745618941826, 0.02289816888588591,
     0.024721179228505613, 0.028933460781869723, 0.023193610054552845, 0.027970753634017995, 0.029193981587314635,
     0.020694685493055524, 0.025819478853837674, 0.022446806345591236, 0.026449669345344914, 0.0284064583573682,
     0.02688870842295861, 0.025170319147425253, 0.023987881082574214, 0.026739671354409814, 0.023238166151300275,
     0.020926589324440314, 0.02563323127912417, 0.028959695803094508, 0.026816500367466207, 0.0288483198406241,
     0.021131957410814643, 0.025230331935556592, 0.027334756787283185, 0.020249314251750514, 0.022626432717765838,
     0.026076482218505732, 0.023001918008732077, 0.02058314487840699, 0.02482106428496525, 0.02169595576192136,
     0.024897625396542403, 0.02259941692010368, 0.020598233125757173]
)[None]  # fmt: skip
KINK_BORE = np.array(
    [2.2468653351379732e-03, 6.7272484726314322e-03, 3.4736210019894738e-03, 3.7887270750404101e-06,
     2.4404385763370754e-03, 5.8733258136210425e-03, 2.5161959156666650e-03, 7.0997264713668438e-03]
)[None]  # fmt: skip


@pytest.mark.parametrize("angles_per_pitch", [24, 48])
def test_lost_motion_peak_where_the_binding_bore_changes(angles_per_pitch):
    drive = table1_drive(43)
    exact = solve(drive, KINK_PROFILE, KINK_BORE, angles_per_pitch=angles_per_pitch).lost_motion_arcmin[0]
    dense = _dense_play(drive, KINK_PROFILE, KINK_BORE, 100_000)  # a scan: it can only fall short of the peak
    assert dense <= exact * (1 + 1e-9)
    assert exact - dense < 2e-4  # the kink's sides: ~0.02 arcmin per 1e-3 rad, 6.3e-5 rad apart
    assert exact > 3.667


def test_fast_lost_motion_peak_where_the_binding_bore_changes():
    from montecarlo.fast.solver import FastSolver

    drive = table1_drive(43)
    exact = solve(drive, KINK_PROFILE, KINK_BORE).lost_motion_arcmin[0]
    fast = FastSolver(drive, 0.03, bore_limit=0.0075).solve(KINK_PROFILE, KINK_BORE)
    assert not fast["exact"][0]  # the fast path's own answer, not the hand-over's
    assert fast["lost_motion_arcmin"][0] == pytest.approx(exact, rel=1e-8)


def test_transmission_error_is_finite_where_a_tip_contact_appears_at_a_switch():
    # Seed 5, IT6/IT7, sample 1599: the incoming pin's contact appears at a lobe tip right
    # at the switch; 8e-14 rad past it round-off (of the compiled contact) said it did not
    # exist yet, the carrier check accepted an infinite λ (its tolerance scaled with |λ|),
    # and the peak-to-peak TE read as infinite.
    drive, profile, bore = _bench_sample(5, 6, 7, 1599)
    result = solve(drive, profile, bore)
    assert np.isfinite(result.te_pp_arcsec[0])
    assert result.fluctuation_percent[0] >= 50  # a tip event
    assert 10 < result.te_pp_arcsec[0] < 20  # the fast path's 14.37 arcsec


def test_switch_onto_a_contact_that_has_just_appeared_at_a_lobe_tip():
    # Seed 9, IT6/IT7, sample 9022 (found by the tip-event sweep): pin 34's contact
    # appears at a lobe tip and crosses pin 28's at once; there its λ is round-off to
    # ~2e-12 rad, and a carrier check to 1e-13 rad could never separate the switch.
    drive, profile, bore = _bench_sample(9, 6, 7, 9022)
    result = solve(drive, profile, bore)
    assert result.fluctuation_percent[0] >= 50  # a tip event
    np.testing.assert_allclose(result.lost_motion_arcmin, 1.15981593, rtol=1e-6)  # the previous release's value
