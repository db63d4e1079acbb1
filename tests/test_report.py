"""Reports: rendered from a small stored run, parsed, and read back from the PDF."""

import json
import re
import shutil
from html.parser import HTMLParser

import browser
import pypdf
import pytest

from montecarlo.cli import main
from studies import SMALL, write_study

HOSTILE = '<script>alert(1)</script> & "co"'
SECTIONS = (
    "recommendation",
    "drive",
    "yield",
    "distributions",
    "curves",
    "regression",
    "methods",
    "glossary",
    "provenance",
)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("report")
    text = SMALL.replace('title = "Small test drive"', "title = '" + HOSTILE + "'").replace(
        "samples = 600", "samples = 300"
    )
    study = write_study(folder, text)
    assert main(["run", str(study), "--out", str(folder / "reports"), "--quiet"]) == 0
    return folder / "reports" / "small"


class _Page(HTMLParser):
    """Collects what the checks need: sections, tags, attributes, open-close balance."""

    BLOCKS = frozenset({"section", "table", "figure", "div", "ul", "thead", "tbody", "header", "svg"})

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.sections, self.tags, self.stack, self.unbalanced = [], [], [], []
        self.attributes, self.table_headers, self.figures = [], 0, []
        self.text = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append(tag)
        self.attributes.append((tag, attrs))
        if tag == "section":
            self.sections.append(attrs.get("id"))
        if tag == "th":
            self.table_headers += 1
        if tag == "div" and attrs.get("role") == "img":
            self.figures.append(attrs.get("aria-label"))
        if tag in self.BLOCKS:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        if tag in self.BLOCKS:
            if not self.stack or self.stack[-1] != tag:
                self.unbalanced.append(tag)
            else:
                self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


@pytest.fixture(scope="module")
def page(run):
    parser = _Page()
    parser.feed((run / "report.html").read_text(encoding="utf-8"))
    parser.close()
    return parser


def test_html_parses_and_holds_every_section_in_order(page):
    assert not page.unbalanced and not page.stack
    assert [s for s in page.sections if s in SECTIONS] == list(SECTIONS)


def test_html_states_the_recommendation_of_the_summary(run, page):
    chosen = json.loads((run / "summary.json").read_text())["recommended"]
    text = " ".join(" ".join(page.text).split())
    assert f"Profile IT{chosen['profile_grade']}, bores IT{chosen['bore_grade']}" in text
    assert f"{100 * chosen['yield']:.1f} %" in text
    # A number and its unit on one line (a no-break space): the PDF's narrow columns broke them.
    html = (run / "report.html").read_text(encoding="utf-8")
    assert f"{100 * chosen['yield']:.1f}\u00a0%" in html and re.search("[0-9]\u00a0mm</td>", html)
    assert not re.search(r"[0-9] (%|µm|mm|arcmin)</td>", html), re.search(r".{40}[0-9] (%|µm|mm|arcmin)</td>", html)


def test_html_is_self_contained_with_described_figures(run, page):
    assert "script" not in page.tags and "link" not in page.tags and "img" not in page.tags
    for tag, attrs in page.attributes:
        for name in ("src", "href"):
            assert not str(attrs.get(name, "")).startswith(("http:", "https:", "//")), (tag, attrs)
    assert len(page.figures) >= 5 and all(page.figures)  # heatmap, cost–yield, distributions, curves, residuals
    assert page.table_headers > 20
    assert "<svg" in (run / "report.html").read_text()


def test_hostile_title_is_escaped_in_html_and_shown_as_text_in_pdf(run, page):
    html = (run / "report.html").read_text(encoding="utf-8")
    assert "<script>" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; &#34;co&#34;" in html
    text = "".join(p.extract_text() for p in pypdf.PdfReader(run / "report.pdf").pages)
    assert "<script>alert(1)</script>" in text


def test_pdf_has_pages_and_the_recommendation(run):
    chosen = json.loads((run / "summary.json").read_text())["recommended"]
    reader = pypdf.PdfReader(run / "report.pdf")
    assert len(reader.pages) >= 3
    text = " ".join(" ".join(p.extract_text() for p in reader.pages).split())
    assert f"Profile IT{chosen['profile_grade']}, bores IT{chosen['bore_grade']}" in text
    assert "Methods and assumptions" in text and "Provenance" in text


def test_report_command_rebuilds_the_report_from_stored_results(run, capsys):
    before = (run / "report.html").read_text(encoding="utf-8")
    (run / "report.html").unlink()
    (run / "report.pdf").unlink()
    assert main(["report", str(run)]) == 0
    assert (run / "report.html").read_text(encoding="utf-8") == before
    assert pypdf.PdfReader(run / "report.pdf").pages


def test_the_report_is_made_from_the_run_files_alone(run, tmp_path):
    # summary.json describes the study as run (drive, zones, distributions, units): the
    # report needs neither the study file nor its copy.
    import shutil

    folder = tmp_path / "copy"
    shutil.copytree(run, folder)
    (folder / "study.toml").unlink()
    (folder / "report.html").unlink()
    assert main(["report", str(folder)]) == 0
    assert (folder / "report.html").read_text(encoding="utf-8") == (run / "report.html").read_text(encoding="utf-8")
    summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    assert summary["units"]["lost_motion_arcmin"] == "arcmin"
    assert summary["drive"]["z1"] == 25 and summary["tolerances"]["tooth_to_tooth"] == 0.3
    assert summary["tolerances"]["profile_distribution"]["kind"] == "uniform"
    assert set(summary["tolerances"]["zones_mm"]) == {"6-7", "8-7"}


def test_report_command_refuses_a_folder_that_is_not_a_run(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert "summary.json" in err and len(err.strip().splitlines()) == 1
    assert list((tmp_path / "empty").iterdir()) == []


@pytest.mark.skipif(browser.CHROMIUM is None, reason="needs Debian's chromium (.ci/run installs it)")
@pytest.mark.parametrize("width", [1280, 390])
def test_the_report_fits_the_screen_in_a_real_browser(run, tmp_path, width):
    # Issue 17: the grade table overflowed at 1280 px; at 390 px provenance and a table ran
    # off the screen and figure text was about 5 px.
    measured = browser.measure(run / "report.html", width, tmp_path)
    assert measured["width"] == width
    assert measured["page"] <= width, f"the page scrolls sideways: {measured['page']} px"
    assert not measured["outside"], measured["outside"][:5]
    assert measured["smallest"] >= 9.0, measured["smallest_at"]
    if width >= 1280:
        assert not measured["scrolling"], measured["scrolling"]  # on a desktop nothing needs its own scrolling
    else:  # a table of labels and values fits a phone by folding its labels (it scrolled until 2026-12-21)
        labelled = [name for name in measured["scrolling"] if name.startswith(("Geometry", "Acceptance"))]
        assert not labelled, labelled


@pytest.mark.skipif(shutil.which("pdftotext") is None, reason="needs poppler's pdftotext (.ci/run installs it)")
def test_the_pdf_keeps_every_word_within_its_margins(run):
    # The page's margins are 14 mm left and right (@page in templates/report.html).
    assert not browser.words_outside_margins(run / "report.pdf", (14.0, 14.0))


def test_the_shipped_example_rebuilds_with_montecarlo_report(tmp_path):
    # Issue 17: `montecarlo report reports/example` failed (it needed files it did not ship).
    import shutil as files
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "reports" / "example"
    folder = tmp_path / "example"
    files.copytree(example, folder)
    (folder / "report.html").unlink()
    assert main(["report", str(folder)]) == 0
    assert "Recommendation" in (folder / "report.html").read_text(encoding="utf-8")


def test_labels_of_points_close_together_do_not_overlap(monkeypatch):
    # The Quick start's cost-against-yield figure printed IT7/IT7 over IT6/IT8 (costs 4.00 and
    # 4.24, yields 91.1 % and 92.3 %) until 2026-12-21.
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from montecarlo.report import figures

    front = [(9, 9, 2.0, 0.107), (8, 9, 2.41, 0.218), (8, 8, 2.83, 0.383), (7, 8, 3.41, 0.658), (7, 7, 4.0, 0.911),
             (6, 8, 4.24, 0.923), (6, 7, 4.83, 0.992)]  # the Quick start's Pareto set  # fmt: skip
    cells = [{"profile_grade": p, "bore_grade": b, "cost": c, "yield_ci_low": y} for p, b, c, y in front]
    cells.append({"profile_grade": 5, "bore_grade": 5, "cost": 8.0, "yield_ci_low": 0.992})
    summary = {"cells": cells, "analysis": {"pareto": [c[:2] for c in front]}, "limits": {"target_yield": 0.9},
               "recommended": cells[4]}  # fmt: skip
    drawn = []
    monkeypatch.setattr(figures, "_svg", lambda fig: drawn.append(fig) or "")
    figures.cost_yield(summary)
    (ax,) = drawn[0].axes
    renderer = FigureCanvasAgg(drawn[0]).get_renderer()
    boxes = [text.get_window_extent(renderer) for text in ax.texts]
    assert [text.get_text() for text in ax.texts] == [f"IT{p}/IT{b}" for p, b, *_ in front]
    assert not [(i, j) for i in range(len(boxes)) for j in range(i) if boxes[i].overlaps(boxes[j])]


def test_a_limit_far_beyond_the_samples_is_noted_not_drawn():
    # A probe of 2026-12-21: a limit of 1e308 overflowed the histogram's axis (a RuntimeWarning
    # on standard error; an error under this suite's filterwarnings).
    import numpy as np
    import pandas as pd

    from montecarlo.report import figures

    rng = np.random.default_rng(1)
    samples = pd.DataFrame({"profile_grade": 7, "bore_grade": 7, "fluctuation_percent": rng.uniform(0.5, 2, 200),
                            "lost_motion_arcmin": rng.uniform(1, 3, 200)})  # fmt: skip
    summary = {"analysis": {"focus": [7, 7]}, "limits": {"fluctuation_percent": 1e308, "lost_motion_arcmin": 2.5}}
    drawn = figures.distributions(summary, samples)
    assert "limit 1e+308 % lies far off the axis" in drawn[0]["note"]
    assert "limit 2.5 arcmin" in drawn[1]["svg"] and "off the axis" not in drawn[1]["note"]


def test_labels_that_cannot_be_placed_cleanly_are_left_out_not_piled_up():
    # The robot-joint study's Pareto set has eight combinations at 0 % yield between costs 3 and 5.
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from montecarlo.report import figures

    fig = figures._pyplot()(figsize=(6.0, 3.6))
    ax = fig.add_subplot()
    points = [(f"IT{7 - i // 2}/IT{7 - i % 2}", 3.0 + 0.25 * i, 0.0) for i in range(8)] + [("IT4/IT4", 9.0, 93.7)]
    ax.plot([p[1] for p in points], [p[2] for p in points], "-o", label="Pareto set")
    ax.legend(loc="lower right")
    unlabelled = figures._labels(ax, points)
    renderer = FigureCanvasAgg(fig).get_renderer()
    boxes = [text.get_window_extent(renderer) for text in ax.texts]
    assert len(ax.texts) + unlabelled == len(points) and 0 < unlabelled < len(points)
    assert "IT4/IT4" in [text.get_text() for text in ax.texts]
    legend = ax.get_legend().get_window_extent(renderer)
    assert not [(i, j) for i in range(len(boxes)) for j in range(i) if boxes[i].overlaps(boxes[j])]
    assert not [box for box in boxes if box.overlaps(legend)]
