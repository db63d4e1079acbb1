"""The disc to cut (montecarlo profile): DXF and SVG read back against the exact curve."""

import xml.etree.ElementTree as ET

import ezdxf
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from montecarlo.cli import main
from montecarlo.io.profile import edge, outline, write_profile
from montecarlo.model.tolerances import bore_zone, profile_zone
from montecarlo.paper.reproduce import table1_drive
from tests.studies import SMALL, write_study

DRIVE = table1_drive(43)
CHORD = 1e-4  # [mm] the default chord tolerance, 0.1 µm


@pytest.fixture(scope="module")
def drawing(tmp_path_factory):
    target = tmp_path_factory.mktemp("profile") / "disc.dxf"
    info = write_profile(DRIVE, 0.0, 7, 8, target, title="Table 1 <drive> & co")
    return info, ezdxf.readfile(target)


def _polyline(doc, layer):
    (line,) = [e for e in doc.modelspace() if e.dxf.layer == layer and e.dxftype() == "LWPOLYLINE"]
    assert line.closed
    return np.array([(x, y) for x, y, *_ in line.get_points()])


def _distance_to_edge(point, offset, theta0, span):
    """Distance from a point to the exact edge within ``span`` of parameter ``theta0``."""

    def squared(t):  # smooth at its minimum, where the distance itself has a kink
        xy, _ = edge(DRIVE, offset, np.array([t]))
        return float(np.sum((xy[0] - point) ** 2))

    found = minimize_scalar(squared, bounds=(theta0 - span, theta0 + span), method="bounded",
                            options={"xatol": 1e-15, "maxiter": 2000})  # fmt: skip
    return float(np.sqrt(min(found.fun, squared(theta0))))


def test_the_profile_read_back_lies_within_the_chord_tolerance_of_the_exact_curve(drawing):
    _, doc = drawing
    points = _polyline(doc, "PROFILE")
    exact, theta = outline(DRIVE, 0.0, CHORD)
    np.testing.assert_array_equal(points, exact)  # the file holds the points, digit for digit
    rng = np.random.default_rng(1)
    for i in rng.choice(len(points) - 1, size=80, replace=False):
        # Each chord's middle within the tolerance of the curve between its ends.
        middle = 0.5 * (points[i] + points[i + 1])
        span = theta[i + 1] - theta[i]
        assert _distance_to_edge(middle, 0.0, theta[i] + span / 2, span) <= CHORD * (1 + 1e-6)
    # The largest deviation over every chord, from the curve's own midpoints: near the tolerance
    # where the curve bends most, never above it.
    mid = 0.5 * (theta[:-1] + theta[1:])
    xy, _ = edge(DRIVE, 0.0, mid)
    a, b = points[:-1], points[1:]
    along = b - a
    cross = np.abs(along[:, 0] * (xy - a)[:, 1] - along[:, 1] * (xy - a)[:, 0]) / np.hypot(*along.T)
    assert CHORD / 3 < cross.max() <= CHORD


def test_the_zone_is_the_grades_offset_and_the_bores_are_the_designed_and_largest(drawing):
    info, doc = drawing
    outer, inner = _polyline(doc, "PROFILE"), _polyline(doc, "PROFILE_ZONE")
    zone = profile_zone(DRIVE, 7)
    assert info["profile_zone_mm"] == zone
    _, theta = outline(DRIVE, zone, CHORD)
    # Every point of the inner limit is the zone's offset away from the designed edge.
    for i in range(0, len(inner), 997):
        assert _distance_to_edge(inner[i], 0.0, theta[i], 1e-3) == pytest.approx(zone, rel=1e-6)
    assert len(outer) > 1000 and len(inner) > 1000
    circles = [e for e in doc.modelspace() if e.dxftype() == "CIRCLE"]
    designed = sorted(c.dxf.radius for c in circles if c.dxf.layer == "BORES")
    largest = sorted(c.dxf.radius for c in circles if c.dxf.layer == "BORES_ZONE")
    assert designed == pytest.approx([DRIVE.output.bore_diameter / 2] * 8)
    assert largest == pytest.approx([DRIVE.output.bore_diameter / 2 + bore_zone(DRIVE, 8)] * 8)
    assert doc.header["$INSUNITS"] == 4


def test_the_svg_is_well_formed_and_escapes_the_title(drawing):
    info, _ = drawing
    root = ET.fromstring(info["svg"].read_text(encoding="utf-8"))
    title = root.find("{http://www.w3.org/2000/svg}title").text
    assert title.startswith("Table 1 <drive> & co")  # escaped in the file, the same text read back
    assert "<drive>" not in info["svg"].read_text(encoding="utf-8")


def test_the_command_writes_both_files_and_refuses_bad_options_in_one_line(tmp_path, capsys):
    study = write_study(tmp_path, SMALL)
    target = tmp_path / "out" / "disc.dxf"
    assert main(["profile", str(study), "--grade", "7", "-o", str(target)]) == 0
    assert target.exists() and target.with_suffix(".svg").exists()
    for bad, words in ((["--grade", "19"], "--grade"), (["--grade", "7", "--chord-um", "0"], "--chord-um"),
                       (["--grade", "7", "--chord-um", "500"], "--chord-um")):  # fmt: skip
        capsys.readouterr()
        try:
            code = main(["profile", str(study), *bad, "-o", str(tmp_path / "bad.dxf")])
        except SystemExit as stop:  # an option argparse refuses
            code = stop.code
        assert code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err
        assert not (tmp_path / "bad.dxf").exists()


def test_a_centred_zone_and_a_bore_class_draw_both_limits(tmp_path):
    # docs/model.md §6.6: a centred profile zone is half its width either side of the designed
    # profile; a G bore's zone starts half its lower deviation beyond the designed bore.
    target = tmp_path / "centred.dxf"
    modification, offset = 0.015, 0.0035
    write_profile(DRIVE, modification, 7, 7, target, centred=True, bore_offset=offset)
    doc = ezdxf.readfile(target)
    limits = [e for e in doc.modelspace() if e.dxf.layer == "PROFILE_ZONE"]
    assert len(limits) == 2
    zone = profile_zone(DRIVE, 7)
    for line, expected in zip(limits, (modification + zone / 2, modification - zone / 2), strict=True):
        points = np.array([(x, y) for x, y, *_ in line.get_points()])
        np.testing.assert_array_equal(points, outline(DRIVE, expected, CHORD)[0])
    radii = sorted({round(e.dxf.radius, 9) for e in doc.modelspace() if e.dxf.layer == "BORES_ZONE"})
    bore = DRIVE.output.bore_diameter / 2
    assert radii == pytest.approx([bore + offset, bore + offset + bore_zone(DRIVE, 7)])
