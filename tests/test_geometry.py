"""Derived geometry (docs/model.md §1, seed Tables 1 and 4) and the refusal of impossible drives."""

import math

import pytest

from montecarlo.model.geometry import Drive, GeometryError, OutputMechanism

# Seed Table 4 (m = 1.5, rc* = 1, x = 0.3): z1 -> (ring pitch radius r2 = R, a_w = e,
# rw1, rw2, h). Printed to 3 decimals; the formulas are exact.
TABLE_4 = {
    21: (16.5, 0.525, 11.025, 11.55, 1.05),
    59: (45.0, 0.525, 30.975, 31.5, 1.05),
    105: (79.5, 0.525, 55.125, 55.65, 1.05),
    143: (108.0, 0.525, 75.075, 75.6, 1.05),
}


@pytest.mark.parametrize("z1", TABLE_4)
def test_table4_derived_geometry(z1):
    drive = Drive.from_module(z1, 1.5, 0.3, 1.0)
    r, e, rw1, rw2, h = TABLE_4[z1]
    assert drive.pin_circle_radius == pytest.approx(r, rel=1e-12)
    assert drive.eccentricity == pytest.approx(e, rel=1e-12)
    assert drive.working_pitch_radii == pytest.approx((rw1, rw2), rel=1e-12)
    assert drive.lobe_height == pytest.approx(h, rel=1e-12)
    assert drive.pin_radius == pytest.approx(1.5)
    assert drive.shortening_coefficient == pytest.approx(0.7)
    assert drive.ring_pins == z1 + 1


def test_table1_bore_is_pin_plus_twice_eccentricity():
    out = OutputMechanism(8, 20.0, 80.0, 22.25)
    drive = Drive.from_module(43, 3.0, 0.25, 1.0, output=out)
    assert drive.eccentricity == pytest.approx(1.125)
    assert drive.designed_bore_clearance == pytest.approx(0.0, abs=1e-12)
    assert drive.pitch_diameter == pytest.approx(129.0)


def test_direct_form_matches_module_form():
    module = Drive.from_module(25, 2.0, 0.3, 1.0)
    direct = Drive(25, 26.0, 0.7, 2.0)
    for name in ("pin_circle_radius", "eccentricity", "pin_radius", "shortening_coefficient", "pitch_diameter"):
        assert getattr(direct, name) == pytest.approx(getattr(module, name), rel=1e-12)


def test_undercut_threshold_of_model():
    # docs/model.md §1.4: z1 = 9, m = 1, x = 0.3 has a smallest convex radius of about 1.53 mm.
    drive = Drive.from_module(9, 1.0, 0.3, 1.0)
    assert drive.min_convex_curvature_radius() == pytest.approx(1.53, abs=0.005)
    with pytest.raises(GeometryError) as error:
        Drive.from_module(9, 1.0, 0.3, 1.6)
    assert error.value.field == "pin_radius" and "undercut" in str(error.value)


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: Drive(21, -16.5, 0.5, 1.0), "pin_circle_radius"),
        (lambda: Drive(21, 16.5, math.nan, 1.0), "eccentricity"),
        (lambda: Drive(21, 16.5, 0.5, math.inf), "pin_radius"),
        (lambda: Drive(2, 16.5, 0.5, 1.0), "z1"),
        (lambda: Drive(21.5, 16.5, 0.5, 1.0), "z1"),
        (lambda: Drive(21, 16.5, 0.8, 0.5), "eccentricity"),  # e·N >= R: looped curve
        (lambda: Drive.from_module(21, 1.5, 1.2, 1.0), "addendum_factor"),
        (lambda: Drive.from_module(21, 0.0, 0.3, 1.0), "module_mm"),
        (lambda: Drive(60, 61.0, 0.5, 3.2), "pin_radius"),  # neighbouring ring pins overlap
        (lambda: Drive.from_module(43, 3, 0.25, 1, OutputMechanism(8, 20, 80, 21.0)), "bore_diameter"),
        (lambda: Drive.from_module(43, 3, 0.25, 1, OutputMechanism(8, 20, 40, 22.25)), "bore_diameter"),
        (lambda: Drive.from_module(43, 3, 0.25, 1, OutputMechanism(8, 20, 110, 22.25)), "bolt_circle_diameter"),
        (lambda: Drive.from_module(43, 3, 0.25, 1, OutputMechanism(0, 20, 80, 22.25)), "output_pins"),
        (lambda: Drive.from_module(43, 3, 0.25, 1, OutputMechanism(8, -20, 80, 22.25)), "output_pin_diameter"),
    ],
)
def test_impossible_geometry_names_the_parameter(build, field):
    with pytest.raises(GeometryError) as error:
        build()
    assert error.value.field == field
