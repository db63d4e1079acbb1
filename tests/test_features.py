"""Features beyond the profile and the bores (docs/model.md §2.3): ring pins short of their
radius, in the exact solver, the fast path and the loaded drive."""

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from montecarlo.fast.loaded import LoadedSolver
from montecarlo.fast.solver import FastSolver
from montecarlo.model.contact import inward
from montecarlo.model.envelope import actual_curve, case_errors, tooth_envelope
from montecarlo.model.geometry import Drive, OutputMechanism
from montecarlo.model.kinematics import solve, solve_or_nan
from montecarlo.model.loaded import Load, solve_loaded, solve_loaded_or_nan
from montecarlo.model.places import AssemblyError, Placement
from montecarlo.paper.reproduce import table1_drive

RIGID = ("fluctuation_percent", "te_pp_arcsec", "phi0_rad", "dphi_rad", "lost_motion_arcmin")


def _errors(drive, samples, seed, profile=0.015, bore=0.008, ring=0.004):
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(0, profile, (samples, drive.z1)),
        rng.uniform(0, bore, (samples, drive.output.output_pins)),
        rng.uniform(0, ring, (samples, drive.ring_pins)),
    )


def test_ring_pins_without_error_change_nothing():
    drive = table1_drive(43)
    profile, bore, _ = _errors(drive, 3, seed=1)
    nothing = np.zeros((3, drive.ring_pins))
    plain, zero = solve(drive, profile, bore), solve(drive, profile, bore, ring_error=nothing)
    fast = FastSolver(drive, 0.02, bore_limit=0.008)
    loaded = LoadedSolver(drive, Load(rated_torque_nm=300.0, face_width_mm=10.0), 0.02)
    for name in RIGID:
        np.testing.assert_array_equal(getattr(plain, name), getattr(zero, name), err_msg=name)
    for solver in (fast, loaded):
        a, b = solver.solve(profile, bore), solver.solve(profile, bore, ring_error=nothing)
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_a_uniform_ring_pin_reduction_is_the_equal_equidistant_offset():
    # Every pin short of its radius by r touches as the nominal pin touches the profile
    # offset r further in: every figure, rigid and loaded, is the offset profile's.
    drive = table1_drive(43)
    profile, bore, _ = _errors(drive, 2, seed=2)
    r = 0.003
    ring = np.full((2, drive.ring_pins), r)
    thin, offset = solve(drive, profile, bore, ring_error=ring), solve(drive, profile + r, bore)
    for name in RIGID:
        np.testing.assert_allclose(getattr(thin, name), getattr(offset, name), rtol=1e-12, err_msg=name)
    fast = FastSolver(drive, 0.02, bore_limit=0.008)
    a, b = fast.solve(profile, bore, ring_error=ring), fast.solve(profile + r, bore)
    for name in RIGID:
        np.testing.assert_allclose(a[name], b[name], rtol=1e-12, err_msg=name)
    load = Load(rated_torque_nm=300.0, face_width_mm=10.0)
    a, b = solve_loaded(drive, profile, bore, load, ring_error=ring), solve_loaded(drive, profile + r, bore, load)
    for name in a:
        np.testing.assert_allclose(a[name], b[name], rtol=1e-12, err_msg=name)
    # And it is not nothing: alone, it is a lost motion of about 2r/(e·z1) (docs/model.md §4,
    # 0.2 % short of it for the Table 1 drive).
    alone = solve(drive, np.zeros((1, drive.z1)), np.zeros((1, 8)), ring_error=ring[:1]).lost_motion_arcmin[0]
    assert alone == pytest.approx(2 * r / (drive.eccentricity * drive.z1) * 10800 / np.pi, rel=5e-3)


def _distance(drive, delta, lobe, disc_angle, centre, point):
    """Distance from ``point`` (complex, fixed frame) to lobe ``lobe``'s flank of the disc's
    surface: the nominal pin-centre curve offset in by the lobe's error and the pin radius
    (docs/model.md §2), by a bounded scalar minimisation, independent of the solver."""
    z1 = drive.z1

    def squared(theta):
        surface, _ = actual_curve(drive, np.array(theta), delta[lobe] + drive.pin_radius)
        return abs(centre + np.exp(1j * disc_angle) * complex(surface) - point) ** 2

    best = np.inf
    for lo, hi in (
        (2 * np.pi * lobe / z1, 2 * np.pi * (lobe + 0.5) / z1),
        (2 * np.pi * (lobe + 0.5) / z1, 2 * np.pi * (lobe + 1) / z1),
    ):
        found = minimize_scalar(squared, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
        best = min(best, found.fun)
    return np.sqrt(best)


def test_a_thin_ring_pin_touches_the_disc_at_its_own_radius():
    # Checked by distances to the disc's surface, not by the offset the solver uses: at the
    # driven disc's angle the carrying pin, of radius rp − r_k, touches the surface and no
    # pin cuts into it.
    drive = Drive.from_module(9, 1.0, 0.3, 1.0)
    rng = np.random.default_rng(4)
    delta = rng.uniform(0, 0.01, (1, drive.z1))
    ring = rng.uniform(0, 0.008, (1, drive.ring_pins))
    angles = rng.uniform(0, 2 * np.pi, 4)
    envelope = tooth_envelope(drive, angles, case_errors(drive, delta, ring), +1)
    n = drive.ring_pins
    for phi, lag, carrier in zip(angles, envelope.rotation[0], envelope.pin[0], strict=True):
        disc = lag - phi / drive.z1
        centre = drive.eccentricity * np.exp(1j * phi)
        clearance = []
        for k in range(n):
            point = drive.pin_circle_radius * np.exp(2j * np.pi * k / n)
            # The pin sits between the lobes either side of its nearest valley.
            theta = (2 * np.pi * k / n + phi / drive.z1) % (2 * np.pi)
            valley = int(np.rint(theta * drive.z1 / (2 * np.pi)))
            near = min(_distance(drive, delta[0], (valley + j) % drive.z1, disc, centre, point) for j in (-1, 0))
            clearance.append(near - (drive.pin_radius - ring[0, k]))
        clearance = np.array(clearance)
        assert clearance[carrier] == pytest.approx(0.0, abs=1e-9)
        assert clearance.min() > -1e-9


def test_fast_paths_follow_the_references_with_ring_pin_errors():
    drive = table1_drive(43)
    profile, bore, ring = _errors(drive, 12, seed=5)
    fast = FastSolver(drive, 0.02, bore_limit=0.008).solve(profile, bore, ring_error=ring)
    exact = solve(drive, profile, bore, ring_error=ring)
    assert not fast["exact"].any()  # the fast path's own answers
    for name in RIGID:
        np.testing.assert_allclose(fast[name], getattr(exact, name), rtol=1e-6, err_msg=name)
    load = Load(rated_torque_nm=300.0, face_width_mm=10.0)
    quick = LoadedSolver(drive, load, 0.02).solve(profile[:3], bore[:3], ring_error=ring[:3])
    reference = solve_loaded(drive, profile[:3], bore[:3], load, ring_error=ring[:3])
    assert not quick["loaded_exact"].any()
    for name in reference:
        np.testing.assert_allclose(quick[name], reference[name], rtol=1e-4, err_msg=name)
    # The tables cover the sum a pin meets on a lobe, and say so when it is outside them.
    with pytest.raises(ValueError, match="ring pins"):
        FastSolver(drive, 0.016, bore_limit=0.008).solve(profile, bore, ring_error=ring)


def test_a_study_with_pin_fits_draws_them_beside_the_same_profile_and_bores(tmp_path):
    from montecarlo.io.study import load_study
    from montecarlo.mc.chunks import Chunk, fast_solver, run_chunk, solver_errors
    from studies import SMALL, write_study

    plain = load_study(write_study(tmp_path, SMALL, "plain.toml"))
    fitted = load_study(
        write_study(tmp_path, SMALL.replace("bore_grades = [7]", 'bore_grades = [7]\noutput_pin_fit = "g6"\n'
                                            'ring_pin_fit = "h5"'), "fitted.toml")
    )  # fmt: skip
    chunk = Chunk(6, 7, 0, 1, 40)
    before, _ = run_chunk(plain, fast_solver(plain), chunk)
    after, _ = run_chunk(fitted, fast_solver(fitted), chunk)
    # The pins come from a stream of their own: the profile and the bores are what they were.
    for name in ("profile_error_mm", "bore_error_mm"):
        np.testing.assert_array_equal(np.stack(before[name]), np.stack(after[name]), err_msg=name)
    ring, pins = np.stack(after["ring_pin_error_mm"]), np.stack(after["output_pin_error_mm"])
    assert ring.shape == (40, 26) and pins.shape == (40, 6)
    assert ring.min() >= 0.0 and ring.max() <= 0.0025  # h5 at 4 mm: IT5 = 5 µm
    assert pins.min() >= 0.0025 and pins.max() <= 0.007  # g6 at 8 mm: −14 to −5 µm
    assert ring.std() > 0 and pins.std() > 0
    # Thinner pins: more lost motion, sample by sample.
    assert np.all(after["lost_motion_arcmin"].to_numpy() > before["lost_motion_arcmin"].to_numpy())
    # And the figures are the exact solver's of the pair offsets and the clearances with the pins'.
    profile, bore, ring = solver_errors(fitted, after.iloc[:3])
    exact = solve(fitted.drive, profile, bore, ring_error=ring)
    for name in RIGID:
        np.testing.assert_allclose(after[name].to_numpy()[:3], getattr(exact, name), rtol=1e-6, err_msg=name)


def _evaluate(tmp_path, head, rows, target="out.csv"):
    """``montecarlo evaluate`` of a table with ``head`` and ``rows`` (lines, without their
    newline), as a user runs it: the finished process and the output's rows (or None)."""
    import csv
    import subprocess
    import sys

    source, out = tmp_path / "cases.csv", tmp_path / target
    source.write_text(head + "".join(row + "\n" for row in rows), encoding="utf-8")
    done = subprocess.run([sys.executable, "-m", "montecarlo", "evaluate", str(source), "-o", str(out)],
                          capture_output=True, text=True)  # fmt: skip
    if not out.exists():
        return done, None
    with out.open(encoding="utf-8") as f:
        return done, list(csv.DictReader(f))


def _refused(tmp_path, head, row, column):
    """A bad row: one line naming ``column``, exit code 2, nothing written."""
    done, out = _evaluate(tmp_path, head, [row], "x.csv")
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert f"column {column}" in done.stderr and out is None


def test_evaluate_takes_pin_columns_as_the_offsets_they_are(tmp_path):
    head = "z1,module_mm,addendum_factor,pin_factor,output_pins,output_pin_diameter_mm,bolt_circle_diameter_mm,"
    head += "bore_diameter_mm,profile_error_mm,ring_pin_error_mm,bore_error_mm,output_pin_error_mm\n"
    drive = "43,3,0.25,1,8,20,80,22.25,"
    rows = ["0.009,,0.005,", "0.004,0.005,0.002,0.003", "-0.001,0.010,-0.001,0.006"]  # the same offsets three ways
    done, out = _evaluate(tmp_path, head, [drive + row for row in rows])
    assert done.returncode == 0, done.stderr
    for name in ("fluctuation_percent", "lost_motion_arcmin", "dphi_rad"):
        assert len({row[name] for row in out}) == 1, name
    for bad, column in (("0,,0,1e9", "output_pin_error_mm"), ("0.001,-0.002,,", "ring_pin_error_mm"),
                        ("0.001,,0.001,-0.002", "output_pin_error_mm")):  # fmt: skip
        _refused(tmp_path, head, drive + bad, column)


# --------------------------------------------------------------------------- pins' places, eccentricity


def _in_place(drive, cases):
    """A placement of every feature at its designed place, given explicitly as zeros."""
    zeros = Placement(*(np.zeros((cases, drive.ring_pins)),) * 2, np.zeros(cases),
                      *(np.zeros((cases, drive.output.output_pins)),) * 4)  # fmt: skip
    assert Placement.of(drive, cases, pin_radial=0.0) is None  # zeros given are nothing moved
    return zeros


def test_pins_in_place_and_the_designed_eccentricity_change_nothing():
    drive = table1_drive(43)
    profile, bore, ring = _errors(drive, 3, seed=2)
    plain = solve(drive, profile, bore, ring_error=ring)
    placed = solve(drive, profile, bore, ring_error=ring, placement=_in_place(drive, 3))
    for name in RIGID:
        np.testing.assert_array_equal(getattr(plain, name), getattr(placed, name), err_msg=name)
    # The contacts of rows that carry the places, all zero, are the designed ones bit for bit.
    narrow = case_errors(drive, profile, ring)
    wide = np.concatenate([narrow, np.zeros((3, 2 * drive.ring_pins + 1))], axis=1)
    angles = np.linspace(0.0, 2 * np.pi, 97)
    for direction in (+1, -1):
        a, b = tooth_envelope(drive, angles, narrow, direction), tooth_envelope(drive, angles, wide, direction)
        np.testing.assert_array_equal(a.rotation, b.rotation)
        np.testing.assert_array_equal(a.rate, b.rate)


@pytest.mark.parametrize("a", [2e-4, -2e-4])
@pytest.mark.parametrize("offset", [0.0, 0.003])
def test_a_ring_turned_about_its_axis_turns_the_disc_with_it(a, offset):
    # Every pin moved on by the angle a (radial R(cos a − 1), tangential R sin a) is the
    # drive turned by a: λ(φ1) = λ₀(φ1 − a) + a(1 + 1/z1), the figures over a turn unchanged.
    # Without a profile offset too, where a pin grazing a lobe tip meets the flank on the
    # side of the tip the turned disc puts it (before: λ a whole lobe off, the drive refused).
    drive = table1_drive(43)
    profile, bore, _ = _errors(drive, 2, seed=3)
    profile = profile * (offset > 0) + offset
    r = drive.pin_circle_radius
    turned = Placement.of(drive, 2, pin_radial=r * (np.cos(a) - 1.0), pin_tangential=r * np.sin(a))
    angles = np.concatenate([np.linspace(-0.01, 0.01, 801), np.random.default_rng(3).uniform(0, 2 * np.pi, 200)])
    rows = case_errors(drive, profile, None, turned)
    # Without an offset a pin passing a lobe tip grazes it: there λ goes like the square root
    # of the pin's distance from the tip, and its round-off (1e-16 mm) reads some 4e-9 rad.
    tolerance = 1e-10 if offset > 0 else 1e-8
    for direction in (+1, -1):
        moved = tooth_envelope(drive, angles, rows, direction).rotation
        nominal = tooth_envelope(drive, angles - a, profile, direction).rotation
        np.testing.assert_allclose(moved, nominal + a * (1 + 1 / drive.z1), rtol=0, atol=tolerance)
    plain, moved = solve(drive, profile, bore), solve(drive, profile, bore, placement=turned)
    np.testing.assert_allclose(moved.lost_motion_arcmin, plain.lost_motion_arcmin, rtol=1e-8)
    if offset > 0:  # (without an offset both are round-off, some 1e-11)
        for name in ("fluctuation_percent", "te_pp_arcsec"):
            np.testing.assert_allclose(getattr(moved, name), getattr(plain, name), rtol=1e-9, err_msg=name)


def test_displaced_pins_and_eccentric_touch_the_disc_where_the_solver_says():
    # Checked by distances to the disc's surface: with every pin off its place, the pin
    # circle larger and the eccentricity short, at the solver's disc angle the carrying
    # pin touches the surface and no pin cuts into it.
    drive = Drive.from_module(9, 1.0, 0.3, 1.0)
    rng = np.random.default_rng(5)
    n = drive.ring_pins
    delta = rng.uniform(0.006, 0.012, (1, drive.z1))
    radial = 0.002 + rng.uniform(-0.002, 0.002, (1, n))
    tangential = rng.uniform(-0.002, 0.002, (1, n))
    shift = -0.0015
    angles = rng.uniform(0, 2 * np.pi, 4)
    rows = case_errors(drive, delta, None, Placement.of(drive, 1, pin_radial=radial, pin_tangential=tangential,
                                                         eccentricity_error=shift))  # fmt: skip
    envelope = tooth_envelope(drive, angles, rows, +1)
    for phi, lag, carrier in zip(angles, envelope.rotation[0], envelope.pin[0], strict=True):
        disc = lag - phi / drive.z1
        centre = (drive.eccentricity + shift) * np.exp(1j * phi)
        clearance = []
        for k in range(n):
            place = np.exp(2j * np.pi * k / n) * (drive.pin_circle_radius + radial[0, k] + 1j * tangential[0, k])
            theta = (2 * np.pi * k / n + phi / drive.z1) % (2 * np.pi)
            valley = int(np.rint(theta * drive.z1 / (2 * np.pi)))
            near = min(_distance(drive, delta[0], (valley + j) % drive.z1, disc, centre, place) for j in (-1, 0))
            clearance.append(near - drive.pin_radius)
        clearance = np.array(clearance)
        assert clearance[carrier] == pytest.approx(0.0, abs=1e-9)
        assert clearance.min() > -1e-9


def _first_order_play(drive, delta, radial=0.0, shift=0.0, count=88_000):
    """Lost motion [arcmin] to first order in the errors, by its own closed form over a dense
    scan of the input angle: a uniform profile offset ``delta``, every pin ``radial`` out,
    the eccentricity ``shift`` short (< 0) or long, the bores without clearance.

    Pin ``k`` at ``θ`` from the line of centres meets its flank along the normal through the
    pitch point, ``u = (P_k − P)/L`` (``L = |P_k − P|``, ``P`` at ``N·e``), of lever arm
    ``a = z1·e·R·sin θ / L`` about the disc's centre. A displacement ``d`` of the pin opens its
    gap by ``d·u``: ``radial·(R − N·e·cos θ)/L`` for a pin moved out; ``−shift·(R cos θ − N·e)/L``
    for the disc's centre moved out along the line of centres. The disc is free by the least
    ``gap/a`` of either side's pins. A short eccentric also frees the flange: bore ``j``
    (``γ_j`` from the eccentric, ``|O2 + i·x·r_j| <= e`` to first order) bounds the flange's turn
    ``x`` against the disc by ``−shift/(r·sin γ_j)`` on the side of its sign."""
    n, z1, e, r = drive.ring_pins, drive.z1, drive.eccentricity, drive.pin_circle_radius
    phi = np.linspace(0.0, 2 * np.pi, count + 1)[:, None]
    theta = 2 * np.pi * np.arange(n)[None, :] / n - phi
    sine, cosine = np.sin(theta), np.cos(theta)
    length = np.sqrt(r * r - 2 * r * n * e * cosine + (n * e) ** 2)
    gap = delta + radial * (r - n * e * cosine) / length - shift * (r * cosine - n * e) / length
    with np.errstate(divide="ignore"):
        free = gap * length / (z1 * e * r * np.abs(sine))
    play = np.where(sine > 1e-12, free, np.inf).min(1) + np.where(sine < -1e-12, free, np.inf).min(1)
    if shift < 0:
        out = drive.output
        gamma = out.bore_angles[None, :] - phi * (1 + 1 / z1)
        bolt = out.bolt_circle_diameter / 2
        play = play - shift / bolt * (1 / np.sin(gamma).max(1) + 1 / (-np.sin(gamma)).max(1))
    return play.max() * 10800 / np.pi


def test_a_larger_pin_circle_alone_gives_its_first_order_lost_motion():
    # The second-order rest falls with the error: 2.2e-5 relative at 0.3 µm, 2.3e-4 at 3 µm.
    drive = table1_drive(43)
    for dr, rel in ((0.0003, 5e-5), (0.003, 5e-4)):
        out = Placement.of(drive, 1, pin_radial=dr)
        alone = solve(drive, np.zeros((1, drive.z1)), np.zeros((1, 8)), placement=out).lost_motion_arcmin[0]
        assert alone == pytest.approx(_first_order_play(drive, 0.0, radial=dr), rel=rel)


def test_a_short_eccentric_gives_its_first_order_lost_motion():
    # With a 3 µm profile offset (the room a shorter eccentric needs): 2.8e-4 relative at
    # 1 µm short (the offset alone: 6e-5).
    drive = table1_drive(43)
    profile = np.full((1, drive.z1), 0.003)
    eccentric = Placement.of(drive, 1, eccentricity_error=-0.001)
    short = solve(drive, profile, np.zeros((1, 8)), placement=eccentric).lost_motion_arcmin[0]
    plain = solve(drive, profile, np.zeros((1, 8))).lost_motion_arcmin[0]
    assert short - plain > 0.15  # the eccentric's own part, some 0.16 arcmin
    assert short == pytest.approx(_first_order_play(drive, 0.003, shift=-0.001), rel=1e-3)


def test_parts_that_stand_into_each_other_are_refused_and_parts_that_fit_are_not():
    drive = table1_drive(43)
    profile, bores = np.full((1, drive.z1), 0.003), np.zeros((1, 8))
    # An eccentric longer than the modification: the pin it points at sits below the root.
    with pytest.raises(AssemblyError, match="roots") as refused:
        solve(drive, profile, bores, placement=Placement.of(drive, 1, eccentricity_error=0.004))
    assert refused.value.parts == "ring"
    # Bores without clearance and an eccentric 10 nm long: no flange angle holds every pin.
    with pytest.raises(AssemblyError, match="output pins no room") as refused:
        solve(drive, profile, bores, placement=Placement.of(drive, 1, eccentricity_error=1e-5))
    assert refused.value.parts == "bores"
    # The loaded reference refuses a pin below the roots too (its grid, four angles a pitch,
    # can miss a bore's narrow jam: it leaves that to the rigid solver, as evaluate does).
    load = Load(rated_torque_nm=300.0, face_width_mm=10.0)
    with pytest.raises(AssemblyError, match="roots"):
        solve_loaded(drive, profile, bores, load, placement=Placement.of(drive, 1, eccentricity_error=0.004))
    # Bores and pins 1 µm and 50 µm out alike fit, without an offset and without clearance.
    for rho in (0.001, 0.05):
        placement = Placement.of(drive, 1, bore_radial=rho, output_pin_radial=rho)
        assert solve(drive, np.zeros((1, drive.z1)), bores, placement=placement).lost_motion_arcmin[0] < 1e-6


def test_a_pin_standing_into_the_disc_is_refused():
    drive = table1_drive(43)
    with pytest.raises(AssemblyError, match="stands into the disc"):
        solve(drive, np.zeros((1, drive.z1)), np.zeros((1, 8)), placement=Placement.of(drive, 1, pin_radial=-0.002))


def test_a_bolt_circle_larger_on_disc_and_flange_alike_is_that_drive():
    # Bores and output pins all ρ out: exactly the drive whose bolt circle is 2ρ larger.
    import dataclasses

    drive = table1_drive(43)
    profile, bore, _ = _errors(drive, 2, seed=6)
    rho = 0.05
    out = Placement.of(drive, 2, bore_radial=rho, output_pin_radial=rho)
    bolt = drive.output.bolt_circle_diameter + 2 * rho
    wider = dataclasses.replace(drive, output=dataclasses.replace(drive.output, bolt_circle_diameter=bolt))
    moved, other = solve(drive, profile, bore, placement=out), solve(wider, profile, bore)
    for name in ("fluctuation_percent", "te_pp_arcsec", "lost_motion_arcmin"):
        np.testing.assert_allclose(getattr(moved, name), getattr(other, name), rtol=1e-9, atol=1e-13, err_msg=name)


def test_output_pins_turned_on_the_flange_turn_the_output_and_keep_the_lost_motion():
    # Every output pin moved on by the angle a is the flange turned back by a: its range
    # moves by −a at every input angle, and the lost motion over a turn stays. (Bores
    # turned on the disc are not the same: they move the bores' play against the teeth'.)
    drive = table1_drive(43)
    profile, bore, _ = _errors(drive, 2, seed=7)
    a, r = 1e-4, drive.output.bolt_circle_diameter / 2
    placement = Placement.of(drive, 2, output_pin_radial=r * (np.cos(a) - 1.0), output_pin_tangential=r * np.sin(a))
    plain = solve(drive, profile, bore)
    moved = solve(drive, profile, bore, placement=placement)
    np.testing.assert_allclose(moved.lost_motion_arcmin, plain.lost_motion_arcmin, rtol=1e-9)
    # Table 13's Δφ starts from the designed zero, which parts off their places do not have.
    assert np.isnan(moved.dphi_rad).all() and np.isfinite(plain.dphi_rad).all()


def test_the_output_range_with_bores_and_pins_off_their_places_is_what_every_bore_allows():
    # Against a direct test of every bore: the flange's largest and smallest turn at which
    # each pin lies inside its bore, by bisection on the distances alone.
    from montecarlo.model.mechanism import Mechanism, output_range

    drive = table1_drive(43)
    rng = np.random.default_rng(8)
    n = drive.output.output_pins
    parts = {name: rng.uniform(-0.004, 0.004, (1, n)) for name in
             ("bore_radial", "bore_tangential", "output_pin_radial", "output_pin_tangential")}  # fmt: skip
    placement = Placement.of(drive, 1, eccentricity_error=-0.002, **parts)
    clearance = rng.uniform(0.01, 0.02, (1, n))
    rows = case_errors(drive, np.zeros((1, drive.z1)), None, placement)
    mechanism = Mechanism.of(drive, clearance, rows, placement)
    r = drive.output.bolt_circle_diameter / 2
    beta = drive.output.bore_angles
    bores = (r + parts["bore_radial"][0] + 1j * parts["bore_tangential"][0]) * np.exp(1j * beta)
    pins = (r + parts["output_pin_radial"][0] + 1j * parts["output_pin_tangential"][0]) * np.exp(1j * beta)
    reach = drive.eccentricity + clearance[0]

    def fits(phi, disc, psi):
        centres = (drive.eccentricity - 0.002) * np.exp(1j * phi) + np.exp(1j * disc) * bores
        return np.all(np.abs(centres - np.exp(1j * psi) * pins) <= reach)

    for phi in rng.uniform(0, 2 * np.pi, 3):
        disc = -phi / drive.z1 + 1e-4
        inside = disc  # the flange at the disc's angle: every pin near its bore's centre
        assert fits(phi, disc, inside)
        for side in (+1, -1):
            lo, hi = inside, inside + side * 0.01
            assert not fits(phi, disc, hi)
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if fits(phi, disc, mid) else (lo, mid)
            found = output_range(drive, np.array([[phi]]), np.array([[disc]]), mechanism, side)[0, 0]
            assert found == pytest.approx(lo, abs=1e-12)


def test_evaluate_takes_the_places_and_refuses_a_pin_standing_into_the_disc(tmp_path):
    drive = table1_drive(43)
    head = "z1,module_mm,addendum_factor,pin_factor,output_pins,output_pin_diameter_mm,bolt_circle_diameter_mm,"
    head += "bore_diameter_mm,profile_error_mm,pin_circle_error_mm,eccentricity_error_mm,bore_circle_error_mm,"
    head += "bolt_circle_error_mm,rated_torque_nm,face_width_mm\n"
    cells = "43,3,0.25,1,8,20,80,22.25,"
    rows = ["0,0.0003,,,,,", "0.003,,-0.001,,,,", "0.003,,,0.02,0.02,,", "0.003,0.001,-0.0005,0.0002,,300,10"]
    done, out = _evaluate(tmp_path, head, [cells + row for row in rows])
    assert done.returncode == 0, done.stderr
    out = [{k: float(v) for k, v in row.items() if v} for row in out]
    assert out[0]["lost_motion_arcmin"] == pytest.approx(_first_order_play(drive, 0.0, radial=0.0003), rel=5e-5)
    assert out[1]["lost_motion_arcmin"] == pytest.approx(_first_order_play(drive, 0.003, shift=-0.001), rel=1e-3)
    # Bores and pins 20 µm out alike: the drive with a bolt circle 40 µm larger.
    import dataclasses

    wider = dataclasses.replace(drive, output=dataclasses.replace(drive.output, bolt_circle_diameter=80.04))
    same = solve(wider, np.full((1, 43), 0.003), np.zeros((1, 8)))
    assert out[2]["lost_motion_arcmin"] == pytest.approx(same.lost_motion_arcmin[0], rel=1e-9)
    placement = Placement.of(drive, 1, pin_radial=0.001, eccentricity_error=-0.0005, bore_radial=0.0002)
    loaded = solve_loaded(drive, np.full((1, 43), 0.003), np.zeros((1, 8)), Load(300.0, 10.0), placement=placement)
    assert out[3]["loaded_lost_motion_arcmin"] == pytest.approx(loaded["loaded_lost_motion_arcmin"][0], rel=1e-9)
    for bad, column in (("0,-0.001,,,,,", "pin_circle_error_mm"), ("0,,0.001,,,,", "eccentricity_error_mm"),
                        ("0.003,0.002,0.0005,,,,", "eccentricity_error_mm"),  # the bores' room, not the pin circle
                        ("0.003,-0.004,,0.01,0.01,,", "pin_circle_error_mm"),  # the disc's room, not the bores
                        ("0.1,-0.1,,,,,", "pin_circle_error_mm"),  # pins touching the whole valley
                        ("0.5,0.1,,,,,", "profile_error_mm")):  # fmt: skip
        _refused(tmp_path, head, cells + bad, column)


def test_evaluate_solves_rows_with_places_together_and_names_the_row_at_fault(tmp_path):
    head = "z1,module_mm,addendum_factor,pin_factor,output_pins,output_pin_diameter_mm,bolt_circle_diameter_mm,"
    head += "bore_diameter_mm,profile_error_mm,bore_error_mm,pin_circle_error_mm,eccentricity_error_mm\n"
    cells = "43,3,0.25,1,8,20,80,22.25,"
    rows = ["0.004,0.002,0.001,", "0.004,0.002,,-0.001", "0.005,,,", "0.003,0.001,0.0005,-0.0005"]
    rows = [cells + row for row in rows]
    done, together = _evaluate(tmp_path, head, rows)
    assert done.returncode == 0, done.stderr
    for row, result in zip(rows, together, strict=True):  # as each row alone
        done, alone = _evaluate(tmp_path, head, [row], "alone.csv")
        assert alone[0] == result
    done, out = _evaluate(tmp_path, head, [*rows[:2], cells + "0.003,,-0.004,", *rows[2:]], "x.csv")
    assert done.returncode == 2 and ":4: column pin_circle_error_mm" in done.stderr and out is None
    # The first row at fault in the file, whatever drive it has; a row's φ0 and Δφ are its own.
    other = "43,2,0.25,1,8,14,50,15.5,"
    bad = [rows[0], other + "0.002,,-0.003,", rows[1], cells + "0.003,,-0.004,"]
    done, out = _evaluate(tmp_path, head, bad, "x.csv")
    assert done.returncode == 2 and ":3: column pin_circle_error_mm" in done.stderr and out is None
    done, mixed = _evaluate(tmp_path, head, [cells + "0.004,0.002,,", cells + "0.004,0.002,0.001,"], "mixed.csv")
    done, alone = _evaluate(tmp_path, head, [cells + "0.004,0.002,,"], "alone.csv")
    assert mixed[0] == alone[0] and mixed[0]["dphi_rad"] and not mixed[1]["dphi_rad"]


def test_the_loaded_drive_takes_the_places():
    # As the test torque falls the loaded lost motion tends to the rigid one, places and all;
    # and a pin circle larger by 3 µm frees the loaded drive as it frees the rigid one.
    drive = table1_drive(43)
    profile, bore, _ = _errors(drive, 1, seed=9)
    profile += 0.002  # room for the eccentric
    placement = Placement.of(drive, 1, pin_radial=0.002, eccentricity_error=-0.001, bore_tangential=0.003)
    rigid = solve(drive, profile, bore, placement=placement).lost_motion_arcmin[0]
    small = Load(rated_torque_nm=300.0, face_width_mm=10.0, test_torque_nm=0.003)
    # The loaded grid's largest play (16 angles a pitch) can only fall short of the rigid
    # solver's refined peak, here a narrow kink where the binding bore changes: by 2.9e-4.
    loaded = solve_loaded(drive, profile, bore, small, 16, placement=placement)["loaded_lost_motion_arcmin"][0]
    plain = solve_loaded(drive, profile, bore, small, 16)["loaded_lost_motion_arcmin"][0]
    assert rigid * (1 - 1e-3) < loaded <= rigid * (1 + 1e-6)
    assert loaded - plain > 0.1


def _placed_cases(drive, cases, seed, pins=0.001, bores=0.001):
    """Profile errors with room for the places (no pin nearer the disc's centre than its
    valleys' roots), clearances with room for the bores' and a placement of every part."""
    rng = np.random.default_rng(seed)
    profile = rng.uniform(0.002, 0.012, (cases, drive.z1))
    n = drive.ring_pins
    places = {
        "pin_radial": rng.uniform(-pins, pins, (cases, n)), "pin_tangential": rng.uniform(-pins, pins, (cases, n)),
        "eccentricity_error": rng.uniform(-pins / 2, pins / 2, cases),
    }  # fmt: skip
    bore = None
    if drive.output is not None:
        m = drive.output.output_pins
        bore = rng.uniform(0.005, 0.008, (cases, m))
        for name in ("bore_radial", "bore_tangential", "output_pin_radial", "output_pin_tangential"):
            places[name] = rng.uniform(-bores, bores, (cases, m))
    return profile, bore, Placement.of(drive, cases, **places)


@pytest.mark.parametrize(
    ("drive", "which"),
    [
        (Drive.from_module(9, 1.0, 0.3, 1.0), "all"),  # small z1, no output mechanism
        (table1_drive(43), "all"),
        (table1_drive(43), "ring"),  # every pin and the eccentric: each pin's contact exact
        (table1_drive(43), "bores"),  # the ring's contacts from the tables, the bores exact
        (table1_drive(43), "eccentric"),  # the eccentric alone moves every pin and bore
        (Drive.from_module(117, 1.0, 0.3, 1.0), "all"),  # large z1
    ],
)
def test_the_fast_path_takes_the_places_as_the_exact_solver_does(drive, which):
    # On the exact solver's grid of the same spacing the two agree to 1e-8 (the TE to 1e-6, as
    # without places): the fast path's contacts of parts off their places are the exact
    # solver's own; what differs is the pruning (bounded by how far each part moved, lobes near
    # the tables' largest offset included), the switches and the peak searches.
    profile, bore, placement = _placed_cases(drive, 5, seed=drive.z1 + len(which))
    if which == "ring":
        placement = Placement.of(drive, 5, pin_radial=placement.pin_radial, pin_tangential=placement.pin_tangential,
                                 eccentricity_error=placement.eccentricity_error)  # fmt: skip
    elif which == "eccentric":
        placement = Placement.of(drive, 5, eccentricity_error=2 * placement.eccentricity_error)
    elif which == "bores":
        placement = Placement.of(
            drive, 5, bore_radial=placement.bore_radial, output_pin_radial=placement.output_pin_radial,
            output_pin_tangential=placement.output_pin_tangential,
        )  # fmt: skip
    fast = FastSolver(drive, 0.012, bore_limit=0.008, place_limit=0.002, bore_place_limit=0.003)
    result = fast.solve(profile, bore, placement=placement, fallback=False)
    exact = solve(drive, profile, bore, placement=placement, angles_per_pitch=fast.angles_per_pitch)
    assert not result["exact"].any()  # the fast path's own answers
    names = ["fluctuation_percent", "te_pp_arcsec"] + (["lost_motion_arcmin"] if bore is not None else [])
    for name in names:  # (the TE's least value is refined on an interpolant, the exact solver's its own way)
        rtol = 1e-6 if name == "te_pp_arcsec" else 1e-8
        np.testing.assert_allclose(result[name], getattr(exact, name), rtol=rtol, err_msg=name)
    assert np.isnan(result["dphi_rad"]).all() and np.isnan(exact.dphi_rad).all()
    # Without the places the figures differ (the test can fail).
    plain = fast.solve(profile, bore, fallback=False)
    assert not np.allclose(plain[names[-1]], result[names[-1]], rtol=1e-4)


def _some_of(drive, placement, which, cases):
    """Only the ``which`` parts of ``placement`` off their places."""
    if which == "ring":
        return Placement.of(drive, cases, pin_radial=placement.pin_radial, pin_tangential=placement.pin_tangential)
    if which == "bores":
        return Placement.of(drive, cases, bore_radial=placement.bore_radial, bore_tangential=placement.bore_tangential,
                            output_pin_radial=placement.output_pin_radial)  # fmt: skip
    return placement


LOADED_PLACES = [
    (table1_drive(43), Load(300.0, 12.0), "all"),
    (table1_drive(43), Load(300.0, 12.0), "ring"),  # the pins exact, the bores from their tables
    (table1_drive(43), Load(300.0, 12.0), "bores"),  # the pins from the tables, the bores exact
    (Drive.from_module(25, 2.0, 0.3, 1.0, OutputMechanism(6, 8.0, 30.0, 9.4)),
     Load(40.0, 8.0, contact_law="linear", contact_stiffness_n_per_mm=2e5), "all"),
    (Drive.from_module(59, 1.5, 0.3, 1.0), Load(150.0, 6.0), "all"),  # no output mechanism
]  # fmt: skip


@pytest.mark.parametrize(("drive", "load", "which"), LOADED_PLACES, ids=["z43", "z43-ring", "z43-bores", "z25-linear",
                                                                          "z59-no-output"])  # fmt: skip
def test_the_loaded_fast_path_takes_the_places_as_the_reference_does(drive, load, which):
    # A pin off its place has its contact between the designed pin's at δ − w and δ + w: the
    # tables prune, the pins that can carry are solved exactly, as the reference solves them,
    # and so are the bores from their centres. Measured: 2e-11 at most.
    profile, bore, placement = _placed_cases(drive, 4, seed=drive.z1)
    placement = _some_of(drive, placement, which, 4)
    solver = LoadedSolver(drive, load, 0.012, place_limit=0.002)
    fast = solver.solve(profile, bore, placement=placement, fallback=False)
    assert not fast["loaded_exact"].any()  # the fast path's own answers
    reference = solve_loaded(drive, profile, bore, load, placement=placement)
    for name in reference:
        np.testing.assert_allclose(fast[name], reference[name], rtol=1e-8, err_msg=name)
    plain = solver.solve(profile, bore, fallback=False)  # the places matter: the test can fail
    assert not np.allclose(plain["loaded_te_pp_arcsec"], fast["loaded_te_pp_arcsec"], rtol=1e-4)


def test_the_loaded_fast_path_hands_parts_that_may_not_fit_to_the_reference():
    # A pin 2 µm off its place on a lobe with 1 µm of offset could stand into the disc: the
    # reference judges it (here: it fits, and its figures are the reference's).
    drive = table1_drive(43)
    profile, bore, placement = _placed_cases(drive, 2, seed=3)
    profile[0, 5] = 0.001
    placement = Placement.of(drive, 2, pin_tangential=np.full((2, drive.ring_pins), 0.002))
    solver = LoadedSolver(drive, Load(300.0, 12.0), 0.012, place_limit=0.002)
    fast = solver.solve(profile, bore, placement=placement)
    assert fast["loaded_exact"].tolist() == [True, False]
    reference = solve_loaded_or_nan(drive, profile[:1], bore[:1], Load(300.0, 12.0), placement=placement[:1])
    for name in reference:
        np.testing.assert_array_equal(fast[name][:1], reference[name], err_msg=name)


def test_a_pin_moved_out_comes_no_nearer_the_disc_than_its_tangential_move_and_the_eccentric_s():
    # Where the disc cannot reach a pin's outer half (2e + |shift| ≤ rp) an outward move takes
    # the pin away from every point of the disc it can touch; else, or moved in, the whole move.
    e, rp = 1.125, 3.0
    size = np.hypot(0.004, 0.0005) + 0.0002  # how far it moved relative to the disc's centre
    # |u|²/(2r) with the pin's own radius r taken as at least rp/2
    assert inward(0.004, 0.0005, 0.0002, e, rp) == pytest.approx(0.0007 + size**2 / 3.0, rel=1e-12)
    assert inward(-0.004, 0.0005, 0.0002, e, rp) == pytest.approx(size, rel=1e-12)
    assert inward(0.004, 0.0005, 0.0002, e, 2.0) == pytest.approx(size, rel=1e-12)
    assert inward(0.0, 0.0, 0.0, e, rp) == 0.0


@pytest.mark.parametrize("drive", [table1_drive(43), Drive.from_module(43, 3.0, 0.25, 0.77)], ids=["z43", "2e-near-rp"])
def test_a_pin_off_its_place_touches_no_earlier_than_the_designed_pin_nearer_by_the_inward_bound(drive):
    # The exact contact of a pin off its place (its rotation μ) against the designed pin's at its
    # offset less contact.inward: never earlier. Moves out, along and with the eccentric's error,
    # on a drive with room (2e/r_p = 0.75) and one near the bound's condition (0.97).
    from montecarlo.model import contact

    rng = np.random.default_rng(7)
    z1, n, r, e = drive.z1, drive.ring_pins, drive.pin_circle_radius, drive.eccentricity
    nearer = 0
    for _ in range(400):
        lobes = rng.uniform(0.0, 0.03, z1)
        k, direction, phi = int(rng.integers(n)), int(rng.choice([1, -1])), rng.uniform(0.0, 2 * np.pi)
        radial, shortfall = rng.uniform(0.0, 0.05) * rng.integers(2), rng.uniform(0.0, 0.01)
        tangential, shift = rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02)
        turn = contact.ring_turn(z1, r, np.where(np.arange(n) == k, tangential, 0.0))
        result, met = contact.flank_at(z1, n, r, e, direction, phi, k, lobes, shortfall, radial, tangential, e + shift,
                                       turn)  # fmt: skip
        if not result[2] or met != contact.lobe(z1, n, direction, phi, k):
            continue  # no contact, or on another lobe than the designed pin's
        offset = lobes[met] + shortfall - contact.inward(radial, tangential, shift, e, drive.pin_radius)
        if offset < 0:
            continue
        moved = direction * result[0]
        designed = contact.flank(z1, n, r, e, direction, phi, k, offset)
        assert not designed[2] or moved >= direction * designed[0] - 1e-12, (k, direction, phi, radial, tangential)
        at_place = contact.flank(z1, n, r, e, direction, phi, k, lobes[met] + shortfall)
        nearer += bool(at_place[2] and moved < direction * at_place[0] - 1e-9)
    assert nearer > 50  # pins that do come nearer than at their place: a bound of 0 would fail


def test_pins_moved_out_beyond_their_lobes_offsets_are_the_fast_paths_own_answers():
    # A pin circle larger by up to 8 µm (an outward class such as H7) against lobes with 1 µm of
    # offset: the pins move away from the disc, so both fast paths answer every sample themselves
    # (bounding each pin's contact from below at δ − (|tangential| + |shift| + ...), not δ − |move|:
    # with the whole move they handed every one to the exact solvers), as the exact solvers do.
    drive = table1_drive(43)
    rng = np.random.default_rng(5)
    cases, n = 4, drive.ring_pins
    profile = rng.uniform(0.001, 0.012, (cases, drive.z1))
    bore = rng.uniform(0.005, 0.008, (cases, drive.output.output_pins))
    placement = Placement.of(drive, cases, pin_radial=np.linspace(0.002, 0.008, cases)[:, None] + np.zeros((1, n)),
                             pin_tangential=rng.uniform(-0.0005, 0.0005, (cases, n)),
                             eccentricity_error=rng.uniform(-0.0002, 0.0002, cases))  # fmt: skip
    fast = FastSolver(drive, 0.012, bore_limit=0.008, place_limit=0.009, bore_place_limit=0.001)
    result = fast.solve(profile, bore, placement=placement, fallback=False)
    assert not result["exact"].any()
    exact = solve(drive, profile, bore, placement=placement, angles_per_pitch=fast.angles_per_pitch)
    for name in ("fluctuation_percent", "te_pp_arcsec", "lost_motion_arcmin"):
        np.testing.assert_allclose(result[name], getattr(exact, name), rtol=1e-6 if "te" in name else 1e-8,
                                   err_msg=name)  # fmt: skip
    load = Load(300.0, 12.0)
    loaded = LoadedSolver(drive, load, 0.012, place_limit=0.009).solve(profile, bore, placement=placement,
                                                                        fallback=False)  # fmt: skip
    assert not loaded["loaded_exact"].any()
    reference = solve_loaded(drive, profile, bore, load, placement=placement)
    for name in reference:
        np.testing.assert_allclose(loaded[name], reference[name], rtol=1e-8, err_msg=name)


def test_the_fast_path_with_every_part_in_place_is_the_designed_drive_bit_for_bit():
    drive = table1_drive(43)
    profile, bore, ring = _errors(drive, 6, seed=4)
    fast = FastSolver(drive, 0.02, bore_limit=0.008, place_limit=0.002, bore_place_limit=0.002)
    plain = FastSolver(drive, 0.02, bore_limit=0.008).solve(profile, bore, ring_error=ring)
    for placement in (None, _in_place(drive, 6)):
        placed = fast.solve(profile, bore, ring_error=ring, placement=placement)
        for name in plain:
            np.testing.assert_array_equal(placed[name], plain[name], err_msg=name)


def test_the_fast_path_hands_parts_that_jam_to_the_exact_solver_and_refuses_places_beyond_its_tables():
    drive = table1_drive(43)
    profile, bore, placement = _placed_cases(drive, 3, seed=8)
    bore[1] = 0.0  # no clearance: an output pin off its place jams in its bore
    fast = FastSolver(drive, 0.012, bore_limit=0.008, place_limit=0.002, bore_place_limit=0.003)
    result = fast.solve(profile, bore, placement=placement)
    assert result["exact"][1] and np.isnan(result["lost_motion_arcmin"][1])  # no figure: it fails every limit
    assert np.isfinite(result["lost_motion_arcmin"][[0, 2]]).all() and not result["exact"][[0, 2]].any()
    with pytest.raises(ValueError, match="place_limit"):
        FastSolver(drive, 0.012, place_limit=0.001).solve(profile, placement=placement)


def test_the_fast_path_hands_parts_that_may_not_fit_to_the_exact_solver():
    # A pin 2 µm in against profile offsets of 1 to 4 µm, and bores moved ±0.1 mm on along the
    # bolt circle in turn: the exact solver refuses both (no figures, the sample fails every
    # limit); the fast path must not answer them itself (it once gave a negative lost motion).
    drive = table1_drive(43)
    rng = np.random.default_rng(2)
    profile = rng.uniform(0.001, 0.004, (2, drive.z1))
    bore = np.full((2, drive.output.output_pins), 0.006)
    radial = np.zeros((2, drive.ring_pins))
    radial[0, 5] = -0.002
    tangential = np.zeros((2, drive.output.output_pins))
    tangential[1] = 0.1 * (-1.0) ** np.arange(drive.output.output_pins)
    placement = Placement.of(drive, 2, pin_radial=radial, bore_tangential=tangential)
    fast = FastSolver(drive, 0.012, bore_limit=0.008, place_limit=0.002, bore_place_limit=0.2)
    result = fast.solve(profile, bore, placement=placement)
    exact = solve_or_nan(drive, profile, bore, ["lost_motion_arcmin"], placement=placement)
    assert not exact["solved"].any()
    assert result["exact"].all() and np.isnan(result["lost_motion_arcmin"]).all()


PLACED = """
profile_modification_mm = 0.008

[tolerances]
profile_grades = [6]
bore_grades = [7]
distribution = "uniform"
tooth_to_tooth = 0.3
pin_position_mm = 0.006
pin_circle_fit = "js5"
eccentricity_tolerance_mm = 0.001
bore_position_mm = 0.004
output_pin_position_mm = 0.004
bolt_circle_fit = "js5"
"""


def _placed_study(tmp_path, changes=(), name="placed.toml", overrides=()):
    """The small test drive with every part's place toleranced (room made for them: a
    profile modification, and bores 20 µm wider than pin and eccentric need); ``changes``:
    ``(old, new)`` replacements in its text, ``overrides`` what ``--set`` gives."""
    from montecarlo.io.study import load_study
    from studies import SMALL, write_study

    head, _, rest = SMALL.partition("[tolerances]")
    limits = rest[rest.index("[limits]") :]
    text = head.replace("bore_diameter_mm = 9.4", "bore_diameter_mm = 9.44") + PLACED + "\n" + limits
    for old, new in changes:
        assert old in text
        text = text.replace(old, new)
    return load_study(write_study(tmp_path, text, name), overrides)


def test_a_study_with_places_draws_them_on_a_stream_of_their_own_inside_their_zones(tmp_path):
    from montecarlo.analysis.contributions import sobol_contributions
    from montecarlo.mc.chunks import Chunk, fast_solver, run_chunk, solver_errors
    from montecarlo.mc.placing import placement_of

    placed = _placed_study(tmp_path)
    plain = placed.replace(pin_position=0.0, pin_circle_fit=None, eccentricity_tolerance=0.0, bore_position=0.0,
                           output_pin_position=0.0, bolt_circle_fit=None)  # fmt: skip
    chunk = Chunk(6, 7, 0, 1, 300)
    before, _ = run_chunk(plain, fast_solver(plain), chunk)
    after, info = run_chunk(placed, fast_solver(placed), chunk)
    for name in ("profile_error_mm", "bore_error_mm"):  # the places come from a stream of their own
        np.testing.assert_array_equal(np.stack(before[name]), np.stack(after[name]), err_msg=name)
    assert "pin_radial_mm" not in before and info["fallback"] == 0
    # Each part inside its zone: a position zone's disc, a circle's class (js5 at 52 and 30 mm:
    # ±6.5 and ±4.5 µm on the diameter), the eccentric's ±1 µm; and reaching its edges.
    for radial, tangential, zone in (("pin_radial_mm", "pin_tangential_mm", 0.006),
                                     ("bore_radial_mm", "bore_tangential_mm", 0.004),
                                     ("output_pin_radial_mm", "output_pin_tangential_mm", 0.004)):  # fmt: skip
        distance = np.hypot(np.stack(after[radial]), np.stack(after[tangential]))
        assert distance.max() <= zone / 2
        # Uniform over the zone's area: the mean square distance is half the zone's radius
        # squared, within four standard errors.
        square = distance.ravel() ** 2 / (zone / 2) ** 2
        assert abs(square.mean() - 0.5) < 4 * square.std() / np.sqrt(square.size)
    circle, bolt, shift = (after[name].to_numpy() for name in ("pin_circle_error_mm", "bolt_circle_error_mm",
                                                                "eccentricity_error_mm"))  # fmt: skip
    for values, edge in ((circle, 0.00325), (bolt, 0.00225), (shift, 0.001)):
        assert 0.95 * edge < np.abs(values).max() <= edge
    # The figures are the exact solver's of each sample's parts where they sit.
    rows = after.iloc[:4]
    profile, bore, ring = solver_errors(placed, rows)
    exact = solve(placed.drive, profile, bore, ring_error=ring, placement=placement_of(placed, rows))
    for name in ("fluctuation_percent", "te_pp_arcsec", "lost_motion_arcmin"):
        np.testing.assert_allclose(rows[name].to_numpy(), getattr(exact, name), rtol=1e-6, err_msg=name)
    assert after["dphi_rad"].isna().all()  # the seed's convention needs every part in place
    assert not np.allclose(after["lost_motion_arcmin"], before["lost_motion_arcmin"], rtol=1e-3)
    # Each place is a feature of the contributions.
    sobol = sobol_contributions(placed, 6, 7, fast_solver(placed), base=32)
    assert set(sobol["groups"]) >= {"ring-pin positions", "pin circle", "eccentric", "bore positions",
                                    "output-pin positions", "bolt circle"}  # fmt: skip
    assert sobol["metrics"]["lost_motion_arcmin"]["output-pin positions"]["total"] > 0


def test_each_feature_takes_a_distribution_of_its_own(tmp_path):
    from montecarlo.mc.placing import draw_places
    from montecarlo.mc.sampling import place_generator
    from montecarlo.run.records import tolerances_record

    own = ('bolt_circle_fit = "js5"\npin_position_distribution = { kind = "normal", cp = 2.0 }\n'
           'eccentricity_distribution = "normal"\nplace_distribution = "uniform"')  # fmt: skip
    study = _placed_study(tmp_path, [('bolt_circle_fit = "js5"', own)])
    assert study.distribution_of("pin_position").cp == 2.0 and study.distribution_of("eccentricity").cp == 1.0
    assert study.distribution_of("bore_position").kind == "uniform"
    places = draw_places(place_generator(study.seed, 6, 7, 0), 4000, study)
    # Normal, σ = (t/2)/(3 cp), cut at the zone: the mean square distance 2σ² (the cut at 6σ
    # changes nothing visible); uniform over the zone's area: (t/2)²/2.
    half = study.pin_position / 2
    square = places["pin_radial_mm"] ** 2 + places["pin_tangential_mm"] ** 2
    assert square.mean() == pytest.approx(2 * (half / 6) ** 2, rel=0.05)
    half = study.bore_position / 2
    square = places["bore_radial_mm"] ** 2 + places["bore_tangential_mm"] ** 2
    assert square.mean() == pytest.approx(half**2 / 2, rel=0.05)
    # Normal within e ± t, σ = t/3 at cp = 1, truncated at 3σ: its standard deviation 0.986 σ.
    shift = places["eccentricity_error_mm"]
    assert shift.std() == pytest.approx(0.986 * study.eccentricity_tolerance / 3, rel=0.05)
    record = tolerances_record(study)["distributions"]
    assert record["pin_position"] == {"kind": "normal", "cp": 2.0, "cpk": None}
    assert record["bore_position"] == {"kind": "uniform"} and "ring_pin" not in record


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ('pin_position_distribution = "worst"', "tolerances.pin_position_distribution: must be uniform, normal"),
        ('pin_position_distribution = { kind = "normal", cpk = 1.0 }',
         "tolerances.pin_position_distribution.cpk: is not a key here; use cp, kind"),
        ('pin_position_distribution = { kind = "normal", cp = 40.0 }',
         "tolerances.pin_position_distribution.cp: must lie between 0.1 and 10"),
        ("pin_position_distribution = 3", "tolerances.pin_position_distribution: must be text or a table"),
        ('ring_pin_distribution = "normal"', "tolerances.ring_pin_distribution: spreads a feature the study does "
                                             "not tolerance"),
        ('ring_pin_distribution = { kind = "normal", cp = 1.0, cpk = 2.0 }',
         "tolerances.ring_pin_distribution.cpk: must be positive and at most cp"),
        # A helper's probe: a cp of 1e308 divided by zero (exit 3); cp or cpk on a kind without them went unread.
        ('ring_pin_distribution = { kind = "normal", cp = 1e308 }',
         "tolerances.ring_pin_distribution.cp: must lie between 0.1 and 10, got 1e+308"),
        ('ring_pin_distribution = { kind = "uniform", cpk = 1.0 }',
         """tolerances.ring_pin_distribution.cpk: is for kind = "normal" only, not 'uniform'"""),
        ('pin_position_distribution = { kind = "uniform", cp = 3 }',
         """tolerances.pin_position_distribution.cp: is for kind = "normal" only"""),
        ("pin_position_distribution = { cp = 3 }", "tolerances.pin_position_distribution.kind: is missing"),
    ],
)  # fmt: skip
def test_a_bad_feature_distribution_is_one_line_naming_the_key(tmp_path, line, message):
    from montecarlo.errors import StudyError

    pins = '\nring_pin_fit = "h6"' if "ring_pin_distribution = {" in line else ""
    extra = 'bolt_circle_fit = "js5"\n' + line + pins
    with pytest.raises(StudyError) as caught:
        _placed_study(tmp_path, [('bolt_circle_fit = "js5"', extra)], "x.toml")
    assert message in str(caught.value) and len(str(caught.value).splitlines()) == 1


def test_a_field_of_a_table_given_on_the_command_line_names_the_option(tmp_path):
    # A helper's probe: a --set table's field was blamed on the file, which has no such value.
    from montecarlo.errors import StudyError

    given = 'tolerances.pin_position_distribution={ kind = "normal", cp = -2 }'
    with pytest.raises(StudyError) as caught:
        _placed_study(tmp_path, overrides=[given])
    assert str(caught.value).startswith(f"--set {given}: tolerances.pin_position_distribution.cp: must be positive")


def test_a_pin_that_wants_a_hair_more_room_is_told_the_digits_that_make_it():
    # A helper's probe: 10.0001 µm against 10 µm printed as "10 µm ... more than 10 µm", and the
    # modification that makes room as the one the study has.
    from montecarlo.io.study import _at_least, _distinct

    assert _distinct(10.0001, 10.0) == ("10.0001", "10")
    assert _at_least(0.0100000500001, 0.01) == "0.0100000501"
    assert _at_least(0.0135, 0.01) == "0.0135"


def test_a_loaded_study_with_places_has_the_references_loaded_figures(tmp_path):
    from montecarlo.mc.audit import solve_exactly
    from montecarlo.mc.chunks import Chunk, fast_solver, loaded_solver, run_chunk, solver_errors
    from montecarlo.mc.placing import placement_of

    load = "[load]\nrated_torque_nm = 40.0\nface_width_mm = 8.0\n\n[limits]"
    placed = _placed_study(tmp_path, [("[limits]", load)])
    plain = placed.replace(pin_position=0.0, pin_circle_fit=None, eccentricity_tolerance=0.0, bore_position=0.0,
                           output_pin_position=0.0, bolt_circle_fit=None)  # fmt: skip
    chunk = Chunk(6, 7, 0, 1, 64)
    frame, info = run_chunk(placed, fast_solver(placed), chunk, loaded_solver(placed))
    assert info["loaded_fallback"] == 0 and frame["loaded_lost_motion_arcmin"].notna().all()
    rows = frame.iloc[:3]
    profile, bore, ring = solver_errors(placed, rows)
    reference = solve_exactly(placed, profile, bore, ring, placement_of(placed, rows))
    for name in ("loaded_lost_motion_arcmin", "torsional_stiffness_nm_per_arcmin", "loaded_te_pp_arcsec"):
        np.testing.assert_allclose(rows[name].to_numpy(), reference[name], rtol=1e-8, err_msg=name)
    before, _ = run_chunk(plain, fast_solver(plain), chunk, loaded_solver(plain))
    assert not np.allclose(before["loaded_te_pp_arcsec"], frame["loaded_te_pp_arcsec"], rtol=1e-3)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        # A pin 3 µm in, the pin circle 3.25 µm and the eccentric 1 µm: 7.25 µm, beyond 5 µm.
        ("profile_modification_mm = 0.008", "profile_modification_mm = 0.005",
         "tolerances.pin_circle_fit: a ring pin can come 7.25 µm nearer the disc's centre"),
        ("bore_diameter_mm = 9.44", "bore_diameter_mm = 9.40",
         "tolerances.bolt_circle_fit: bores, output pins and the eccentric can sit 7.25 µm off"),
        ("bore_diameter_mm = 9.44", "bore_diameter_mm = 9.40", "a bore_diameter_mm of at least 9.4145"),
        # The part that takes most of the room is the one named: here the eccentric's 4 µm.
        ("eccentricity_tolerance_mm = 0.001", "eccentricity_tolerance_mm = 0.004",
         "tolerances.eccentricity_tolerance_mm: a ring pin can come 10.25 µm nearer"),
        ("pin_position_mm = 0.006", "pin_position_mm = 0.9", "tolerances.pin_position_mm: with the profile zone"),
        # Absurd sizes are named in mm, never "inf µm", nor an internal error.
        ("pin_position_mm = 0.006", "pin_position_mm = 1e308", "a ring pin can meet 5e+307 mm of offset"),
        ("bore_position_mm = 0.004", "bore_position_mm = 1e308",
         "tolerances.bore_position_mm: bores, output pins and the eccentric can sit 5e+307 mm off their places"),
        ("profile_modification_mm = 0.008", "profile_modification_mm = 1e308",
         "drive.profile_modification_mm: 1e+308 mm, with IT"),
        ('bolt_circle_fit = "js5"', 'bolt_circle_fit = "js5"\nplace_distribution = "normal"\ncp = 1e300',
         "tolerances.cp: must lie between 0.1 and 10, got 1e+300"),
        ('bolt_circle_fit = "js5"', 'bolt_circle_fit = "js5"\nplace_distribution = "worst"',
         "tolerances.place_distribution: must be uniform or normal"),
        ("pin_position_mm = 0.006", "pin_position_mm = -0.001", "tolerances.pin_position_mm: must not be negative"),
        ('bolt_circle_fit = "js5"', 'bolt_circle_fit = "x"', "tolerances.bolt_circle_fit: "),
    ],
)  # fmt: skip
def test_a_study_with_places_it_has_no_room_for_is_refused(tmp_path, old, new, message):
    from montecarlo.errors import StudyError

    with pytest.raises(StudyError) as caught:
        _placed_study(tmp_path, [(old, new)], "x.toml")
    assert message in str(caught.value) and len(str(caught.value).splitlines()) == 1


def test_normal_places_are_a_circular_normal_cut_at_the_zone(tmp_path):
    # σ = (t/2)/(3 cp); cut at t/2 the mean square distance is 2σ² − (t/2)² q/(1 − q), q = exp(−(t/2)²/2σ²).
    from montecarlo.mc.placing import places_from_uniform, variates

    study = _placed_study(
        tmp_path, [('bolt_circle_fit = "js5"', 'bolt_circle_fit = "js5"\nplace_distribution = "normal"')]
    )
    assert study.place_distribution.kind == "normal" and study.place_distribution.cpk is None
    u = np.random.default_rng(4).random((4000, variates(study)))
    places = places_from_uniform(study, u)
    distance = np.hypot(places["pin_radial_mm"], places["pin_tangential_mm"]).ravel()
    edge, sigma = 0.003, 0.003 / 3
    q = np.exp(-(edge**2) / (2 * sigma**2))
    expected = 2 * sigma**2 - edge**2 * q / (1 - q)
    assert distance.max() <= edge
    assert abs((distance**2).mean() - expected) < 4 * (distance**2).std() / np.sqrt(distance.size)
    shift = places["eccentricity_error_mm"]
    assert abs(shift.mean()) < 4 * shift.std() / np.sqrt(shift.size)  # centred


def test_this_process_s_fast_solver_follows_each_study_s_places(tmp_path):
    # The analyses of a sweep's second combination once took the first one's solver, whose
    # tables did not reach its wider places, and the run stopped.
    from montecarlo.run.executors import solver_of

    narrow = _placed_study(tmp_path)
    wide = narrow.replace(pin_position=2 * narrow.pin_position, bore_position=1.5 * narrow.bore_position)
    for study in (narrow, wide, narrow):
        solver = solver_of(study)
        assert (solver.place_limit, solver.bore_place_limit) == (study.place_limit, study.bore_place_limit)
