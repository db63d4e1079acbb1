"""Reports of a run: HTML (jinja2, every user string escaped) and PDF, and the runs index."""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path

import jinja2

from .runner import write_text


def _template(name: str) -> str:
    """A template's text: installed as ``montecarlo.templates``, or ``templates/`` of a checkout."""
    try:
        return resources.files("montecarlo.templates").joinpath(name).read_text(encoding="utf-8")
    except ModuleNotFoundError:  # running from a source tree, where templates/ sits beside the package
        return (Path(__file__).resolve().parent.parent / "templates" / name).read_text(encoding="utf-8")


def _environment() -> jinja2.Environment:
    loader = jinja2.FunctionLoader(_template)
    env = jinja2.Environment(loader=loader, autoescape=True, undefined=jinja2.StrictUndefined)

    def num(value) -> str:
        if value is None:
            return "–"
        if isinstance(value, str):
            return value
        if math.isinf(value):
            return "∞"
        return f"{value:.3g}"

    env.filters["num"] = num
    return env


def write_report(folder: Path) -> None:
    """``report.html`` and ``report.pdf`` of a run folder, from its stored results."""
    summary = json.loads((folder / "summary.json").read_text())
    provenance = _provenance(folder)
    html = _environment().get_template("report.html").render(summary=summary, provenance=provenance)
    write_text(folder / "report.html", html)
    _write_pdf(folder, summary)


def _provenance(folder: Path) -> dict:
    """The run's provenance.json, with the distribution described for the methods section."""
    data = json.loads((folder / "provenance.json").read_text())
    data.setdefault("distribution", "see study.toml")
    return data


def _write_pdf(folder: Path, summary: dict) -> None:
    """A one-page PDF of the answer and the table of combinations (matplotlib, vector)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.figure import Figure

    figure = Figure(figsize=(8.27, 11.69))
    figure.text(0.06, 0.95, summary["title"], fontsize=14, weight="bold")
    chosen = summary.get("recommended")
    answer = (
        f"Recommended: profile IT{chosen['profile_grade']}, bores IT{chosen['bore_grade']}, cost {chosen['cost']:.2f}, "
        f"yield {100 * chosen['yield']:.1f} % (lower bound {100 * chosen['yield_ci_low']:.1f} %)"
        if chosen
        else f"No recommendation: {summary.get('reason', '')}"
    )
    figure.text(0.06, 0.92, answer, fontsize=9, wrap=True)
    rows = [
        [f"IT{c['profile_grade']}", f"IT{c['bore_grade']}", f"{c['cost']:.2f}", f"{100 * c['yield']:.1f}",
         f"{100 * c['yield_ci_low']:.1f}–{100 * c['yield_ci_high']:.1f}"]
        for c in summary["cells"]
    ]  # fmt: skip
    axes = figure.add_axes((0.06, 0.05, 0.88, 0.84))
    axes.axis("off")
    table = axes.table(
        cellText=rows, colLabels=["profile", "bores", "cost", "yield [%]", "interval [%]"], loc="upper center"
    )
    table.auto_set_font_size(False)
    table.set_fontsize(7)
    pdf_path = folder / "report.pdf"
    temporary = pdf_path.with_name(".report.pdf.tmp")
    with PdfPages(temporary) as pdf:
        pdf.savefig(figure)
    temporary.replace(pdf_path)


def write_index(out: Path) -> None:
    """``<out>/index.html``: every run folder with its date, answer, yield and status."""
    runs = []
    for folder in sorted(p for p in out.iterdir() if p.is_dir() and (p / "study.toml").exists()):
        provenance = folder / "provenance.json"
        summary_path = folder / "summary.json"
        status = "complete" if provenance.exists() else "incomplete"
        entry = {"name": folder.name, "title": folder.name, "finished": None, "recommendation": "",
                 "yield": "", "status": status, "link": None}  # fmt: skip
        if summary_path.exists():
            summary = json.loads(summary_path.read_text())
            entry["title"] = summary.get("title", folder.name)
            chosen = summary.get("recommended")
            entry["recommendation"] = (
                f"IT{chosen['profile_grade']} / IT{chosen['bore_grade']}" if chosen else "none reaches the target"
            )
            entry["yield"] = f"{100 * chosen['yield']:.1f} %" if chosen else ""
        if provenance.exists():
            entry["finished"] = json.loads(provenance.read_text()).get("finished")
        if (folder / "report.html").exists():
            entry["link"] = f"{folder.name}/report.html"
        runs.append(entry)
    write_text(out / "index.html", _environment().get_template("index.html").render(runs=runs))
