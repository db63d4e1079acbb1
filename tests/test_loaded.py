"""The loaded drive (docs/model.md §8) against closed forms, limits and its own refinements."""

import numpy as np
import pytest

from montecarlo.model import loaded
from montecarlo.model.geometry import Drive
from montecarlo.model.kinematics import solve
from montecarlo.paper.reproduce import table1_drive

TABLE1 = table1_drive(43)
BARE = Drive(TABLE1.z1, TABLE1.pin_circle_radius, TABLE1.eccentricity, TABLE1.pin_radius)  # no output mechanism


def _linear(k: float = 1e5, torque: float = 100.0) -> loaded.Load:
    return loaded.Load(rated_torque_nm=torque, face_width_mm=10.0, contact_law="linear", contact_stiffness_n_per_mm=k)


def test_zero_errors_linear_law_match_the_many_pin_closed_forms():
    # docs/model.md §8.5 checks: F_max = 4T/(z_p z1 e), stiffness k z_p (e z1)²/4, within 2 %.
    k, torque = 1e5, 100.0
    angles = np.linspace(0.0, 2 * np.pi / BARE.ring_pins, 5)
    twist, forces = loaded.twist(BARE, _linear(k, torque), angles, np.zeros(BARE.z1), None, torque)
    zp, z1, e = BARE.ring_pins, BARE.z1, BARE.eccentricity
    t = torque * 1000.0  # N·mm
    np.testing.assert_allclose(forces.max(axis=1), 4 * t / (zp * z1 * e), rtol=0.02)
    np.testing.assert_allclose(t / (twist + angles / z1), k * zp * (e * z1) ** 2 / 4, rtol=0.02)
    assert np.all((forces > 0).sum(axis=1) >= zp // 2 - 1)  # the loaded half carries at once


def test_forces_are_proportional_to_the_lever_arms_at_zero_error():
    angles = np.array([0.01])
    _, forces = loaded.twist(BARE, _linear(), angles, np.zeros(BARE.z1), None, 100.0)
    side = loaded._ring_side(BARE, angles, np.zeros(BARE.z1), +1)
    carrying = forces[0] > 0
    ratio = forces[0, carrying] / side.arm[0, carrying]
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)


def test_lever_arms_match_the_closed_form_and_the_profile_error_derivative():
    # a_k = e z1 sin γ / sqrt(1 + K² − 2K cos γ), K = e z_p / R (docs/model.md §8.5), and an
    # equidistant offset δ is a normal gap, closed by a turn δ/a_k.
    phi = np.array([0.02])
    side = loaded._ring_side(BARE, phi, np.zeros(BARE.z1), +1)
    zp, z1, e, r = BARE.ring_pins, BARE.z1, BARE.eccentricity, BARE.pin_circle_radius
    k_ratio = e * zp / r
    pins = np.flatnonzero(side.gap[0] == 0)
    gamma = 2 * np.pi * pins / zp - phi[0]  # the pin's angle from the line of centres
    closed = e * z1 * np.abs(np.sin(gamma)) / np.sqrt(1 + k_ratio**2 - 2 * k_ratio * np.cos(gamma))
    np.testing.assert_allclose(side.arm[0, pins], closed, rtol=1e-6, atol=1e-9)
    # Away from the line of centres (where λ(δ) bends, a branch point at the valley root).
    small, away = 1e-7, pins[side.arm[0, pins] > 0.1 * e * z1]
    shifted = loaded._ring_side(BARE, phi, np.full(BARE.z1, small), +1)
    moved = shifted.first[0] + shifted.gap[0, away] - side.first[0]
    np.testing.assert_allclose(moved, small / side.arm[0, away], rtol=1e-4)


def test_the_hertz_law_is_near_palmgrens_formula_for_steel():
    # Palmgren's empirical line contact, w = 3.84e-5 F^0.9 / b^0.8 (mm, N): an
    # independent check of the Johnson approach for a ring pin on a lobe.
    load = loaded.Load(rated_torque_nm=100.0, face_width_mm=10.0)
    forces = np.array([200.0, 1000.0, 5000.0])
    w = loaded.approach(load, forces, np.full(3, 5.0), np.full(3, 20.0))
    palmgren = 3.84e-5 * forces**0.9 / 10.0**0.8
    np.testing.assert_allclose(w, palmgren, rtol=0.15)
    back, _ = loaded.force(load, w, np.full(3, 5.0), np.full(3, 20.0))
    np.testing.assert_allclose(back, forces, rtol=1e-10)


def test_small_test_torque_gives_the_rigid_lost_motion():
    profile, bore = np.full((1, 43), 0.009), np.full((1, 8), 0.0045)
    load = loaded.Load(rated_torque_nm=500.0, face_width_mm=10.0, test_torque_nm=1e-6)
    figures = loaded.solve_loaded(TABLE1, profile, bore, load, angles_per_pitch=96)
    rigid = solve(TABLE1, profile, bore).lost_motion_arcmin
    np.testing.assert_allclose(figures["loaded_lost_motion_arcmin"], rigid, rtol=2e-4)
    heavier = loaded.solve_loaded(TABLE1, profile, bore, loaded.Load(500.0, 10.0), angles_per_pitch=8)
    assert heavier["loaded_lost_motion_arcmin"][0] > rigid[0]  # the test torque twists the drive too


def test_twist_is_monotone_in_the_torque_and_stiffness_rises_with_face_width():
    rng = np.random.default_rng(3)
    profile, bore = rng.uniform(0, 0.0125, 43), rng.uniform(0, 0.0105, 8) + TABLE1.designed_bore_clearance
    angles = np.array([0.4, 2.0])
    load = loaded.Load(rated_torque_nm=500.0, face_width_mm=10.0)
    torques = [-500, -100, -15, -1, 1, 15, 100, 250, 500]
    twists = np.array([loaded.twist(TABLE1, load, angles, profile, bore, t)[0] for t in torques])
    assert np.all(np.diff(twists, axis=0) > 0)
    narrow = loaded.solve_loaded(TABLE1, profile[None], bore[None] - TABLE1.designed_bore_clearance, load)
    wide = loaded.solve_loaded(
        TABLE1, profile[None], bore[None] - TABLE1.designed_bore_clearance, loaded.Load(500.0, 20.0)
    )
    assert wide["torsional_stiffness_nm_per_arcmin"][0] > narrow["torsional_stiffness_nm_per_arcmin"][0]


def test_a_rigid_tip_event_has_finite_loaded_figures_that_converge():
    # Seed 5, IT7/IT7, sample 867 of the tip-event sweep: rigid fluctuation 103 %.
    from montecarlo.bench import bench_study
    from montecarlo.mc.sampling import BLOCK, Distribution, block_generator, draw_block

    study = bench_study(BLOCK)
    pz, bz = study.zones(7, 7)
    errors = draw_block(block_generator(5, 7, 7, 1), BLOCK, 43, 8, pz, bz, Distribution(), Distribution())
    profile, bore = errors.profile[367][None], errors.bore[367][None]
    assert solve(TABLE1, profile, bore).fluctuation_percent[0] > 50
    load = loaded.Load(rated_torque_nm=500.0, face_width_mm=10.0)
    coarse, fine, finer = (loaded.solve_loaded(TABLE1, profile, bore, load, a) for a in (8, 16, 32))
    for name in loaded.FIGURES:
        assert np.isfinite(finer[name]).all(), name
    for name in ("loaded_lost_motion_arcmin", "torsional_stiffness_nm_per_arcmin", "loaded_te_pp_arcsec"):
        assert abs(finer[name][0] - fine[name][0]) <= abs(fine[name][0] - coarse[name][0]) + 1e-3 * abs(finer[name][0])
        np.testing.assert_allclose(fine[name], finer[name], rtol=0.02, err_msg=name)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"rated_torque_nm": -1.0}, "rated_torque_nm"),
        ({"face_width_mm": 0.0}, "face_width_mm"),
        ({"contact_law": "spring"}, "contact_law"),
        ({"contact_law": "linear"}, "contact_stiffness_n_per_mm"),
        ({"contact_stiffness_n_per_mm": 1e5}, "contact_stiffness_n_per_mm"),
        # A probe of 2026-12-21: 1e17 made the audit stop a run (round-off), 1e-3 a lost motion
        # of 10⁵ degrees and a run that did not end.
        ({"contact_law": "linear", "contact_stiffness_n_per_mm": 1e17}, "contact_stiffness_n_per_mm"),
        ({"contact_law": "linear", "contact_stiffness_n_per_mm": 1e-3}, "contact_stiffness_n_per_mm"),
        ({"contact_law": "linear", "contact_stiffness_n_per_mm": True}, "contact_stiffness_n_per_mm"),
        ({"rated_torque_nm": True}, "rated_torque_nm"),  # a truth value is not 1 N·m
        ({"test_torque_nm": 600.0}, "test_torque_nm"),
        ({"poisson_ratio": 0.5}, "poisson_ratio"),
    ],
)
def test_a_bad_load_names_its_field(changes, field):
    with pytest.raises(loaded.LoadError) as error:
        loaded.Load(**{"rated_torque_nm": 500.0, "face_width_mm": 10.0, **changes})
    assert error.value.field == field


def test_evaluate_gives_the_loaded_figures_of_the_zero_error_linear_case(tmp_path):
    import csv

    from montecarlo.cli import main

    source = tmp_path / "cases.csv"
    source.write_text(
        "z1,module_mm,addendum_factor,pin_factor,profile_error_mm,rated_torque_nm,face_width_mm,contact_law,"
        "contact_stiffness_n_per_mm\n"
        "43,3,0.25,1,0,100,10,linear,100000\n"
        "43,3,0.25,1,0.009,,,,\n",
        encoding="utf-8",
    )
    assert main(["evaluate", str(source), "-o", str(tmp_path / "out.csv")]) == 0
    rows = list(csv.DictReader((tmp_path / "out.csv").read_text(encoding="utf-8").splitlines()))
    drive = table1_drive(43)
    zp, z1, e, k = drive.ring_pins, drive.z1, drive.eccentricity, 1e5
    stiffness = k * zp * (e * z1) ** 2 / 4 / 1000 / loaded.ARCMIN_PER_RAD  # N·m per arcmin
    assert float(rows[0]["torsional_stiffness_nm_per_arcmin"]) == pytest.approx(stiffness, rel=0.02)
    assert float(rows[0]["max_pin_force_n"]) == pytest.approx(4 * 100e3 / (zp * z1 * e), rel=0.02)
    assert rows[1]["loaded_lost_motion_arcmin"] == ""  # no torque, no loaded figures


@pytest.mark.parametrize(
    ("cells", "column"),
    [
        ("500,,", "face_width_mm"),
        ("500,10,spring", "contact_law"),
        ("-5,10,", "rated_torque_nm"),
        ("5000000,1,", "rated_torque_nm"),  # far beyond what a 1 mm wide contact can take
    ],
)
def test_evaluate_names_a_bad_load_column(tmp_path, capsys, cells, column):
    from montecarlo.cli import main

    source = tmp_path / "cases.csv"
    source.write_text(
        "z1,module_mm,addendum_factor,pin_factor,profile_error_mm,rated_torque_nm,face_width_mm,contact_law\n"
        f"43,3,0.25,1,0.009,{cells}\n",
        encoding="utf-8",
    )
    assert main(["evaluate", str(source), "-o", str(tmp_path / "out.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert f"cases.csv:2: column {column}:" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out.csv").exists()
