"""Small study files for the tests (a z1 = 25 drive, m = 2, with six output pins)."""

SMALL = """
[study]
name = "small"
title = "Small test drive"
seed = 7
samples = 600

[drive]
z1 = 25
module_mm = 2.0
addendum_factor = 0.3
pin_factor = 1.0
output_pins = 6
output_pin_diameter_mm = 8.0
bolt_circle_diameter_mm = 30.0
bore_diameter_mm = 9.4

[tolerances]
profile_grades = [6, 8]
bore_grades = [7]
distribution = "uniform"
tooth_to_tooth = 0.3

[limits]
fluctuation_percent = 3.0
lost_motion_arcmin = 4.0
target_yield = 0.5
confidence = 0.95
"""


def write_study(folder, text=SMALL, name="small.toml"):
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path
