"""Reports of a run: HTML (jinja2, every user string escaped), its PDF (WeasyPrint), the index.

The report is made from the files of a run folder alone (``summary.json``, which
describes the study as run, ``provenance.json``, ``samples.parquet`` and, where there
is one, ``curves.parquet``), so ``montecarlo report RUN_DIR`` rebuilds it without
solving anything or reading the study again. Figures are
matplotlib SVG, inline in the HTML (and so vector in the PDF); text stays text in them.
"""

from __future__ import annotations

import json
import logging
import warnings
from importlib import resources
from pathlib import Path

import jinja2
import pandas as pd

from ..errors import InputError
from ..io.files import atomic_write, write_text
from .figures import (
    LOADED_FIGURES,
    contributions_chart,
    cost_yield,
    curves,
    distributions,
    heatmap,
    pin_loads,
    residuals,
    twist_curve,
)
from .format import fixed, micrometres, num, pct, ppm, relative_percent

log = logging.getLogger("montecarlo")

LOADED_LIMITS = (
    ("loaded_lost_motion_arcmin", "lost motion at ±test torque", "arcmin"),
    ("torsional_stiffness_nm_per_arcmin", "torsional stiffness", "N·m/arcmin"),
    ("loaded_te_pp_arcsec", "transmission error at rated torque", "arcsec"),
)
"""The loaded limits a study can set, as the report names them."""


class ReportError(InputError):
    """The folder is not a run folder the report can be made from."""


def _template(name: str) -> str:
    """A template's text: installed as ``montecarlo.templates``, or ``templates/`` of a checkout."""
    try:
        return resources.files("montecarlo.templates").joinpath(name).read_text(encoding="utf-8")
    except ModuleNotFoundError:  # running from a source tree, where templates/ sits beside the package
        return (Path(__file__).resolve().parents[2] / "templates" / name).read_text(encoding="utf-8")


def _environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FunctionLoader(_template), autoescape=True, undefined=jinja2.StrictUndefined)
    env.filters["num"] = num
    # A number and its unit on one line: the PDF's narrow columns broke "10.5 µm" and "100.0 %".
    env.filters["pct"] = lambda value, digits=1: _unbroken(pct(value, digits))
    env.filters["relpct"] = lambda value: _unbroken(relative_percent(value))
    env.filters["ppm"] = ppm
    env.filters["fixed"] = fixed
    env.filters["um"] = lambda mm: "–" if mm is None else _unbroken(micrometres(mm))
    return env


def _unbroken(text: str) -> str:
    """``text`` with its spaces no-break spaces (U+00A0)."""
    return text.replace(" ", "\u00a0")


# --------------------------------------------------------------------------- figures


# --------------------------------------------------------------------------- the report


def _describe(distribution: dict) -> str:
    kind = distribution["kind"]
    if kind == "normal":
        text = f"normal, truncated to the zone, cp = {distribution['cp']:g}"
        cpk = distribution.get("cpk")
        return text + (f", cpk = {cpk:g}" if cpk is not None else ", centred")
    if kind == "empirical":
        return f"empirical ({distribution['measured_fractions']} measured fractions, resampled)"
    if kind == "worst":
        return "every feature at its zone limit (the paper's worst case)"
    return "uniform over the zone"


def _drive_rows(drive: dict) -> list[tuple[str, str]]:
    rows = [
        ("lobes z1 / ring pins z2", f"{drive['z1']} / {drive['ring_pins']}"),
        ("reduction ratio i0", f"{drive['z1']}"),
    ]
    if drive.get("module_mm") is not None:
        rows.append(("module m", f"{drive['module_mm']:g} mm"))
    rows += [
        ("ring-pin circle radius R", f"{drive['pin_circle_radius_mm']:.4g} mm"),
        ("eccentricity e", f"{drive['eccentricity_mm']:.4g} mm"),
        ("ring-pin radius rp", f"{drive['pin_radius_mm']:.4g} mm"),
        ("pitch diameter (profile tolerance size)", f"{drive['pitch_diameter_mm']:.4g} mm"),
    ]
    if "output_pins" in drive:
        rows += [
            ("output pins N_cs × diameter d_cs", f"{drive['output_pins']} × {drive['output_pin_diameter_mm']:g} mm"),
            ("bolt circle D", f"{drive['bolt_circle_diameter_mm']:g} mm"),
            ("bore diameter d_p (bore tolerance size)", f"{drive['bore_diameter_mm']:g} mm"),
            ("designed radial bore clearance", micrometres(drive["designed_bore_clearance_mm"])),
        ]
    if drive.get("profile_modification_mm"):
        rows.append(("designed profile modification", f"{1000 * drive['profile_modification_mm']:.3g} µm"))
    return [(name, _unbroken(value)) for name, value in rows]


def read_run_json(path: Path) -> dict:
    """A run folder's JSON record (``summary.json``, ``provenance.json``); a damaged one is
    one line naming it."""
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as error:
        raise ReportError(f"{path}: damaged ({error}); run the study again") from None
    if not isinstance(value, dict):
        raise ReportError(f"{path}: damaged (not a JSON object); run the study again")
    return value


def context(folder: Path) -> dict:
    """Everything the template needs, read from a run folder."""
    for name in ("summary.json", "provenance.json", "samples.parquet"):
        if not (folder / name).exists():
            raise ReportError(f"{folder}: no {name}; not a finished run folder (run the study first)")
    summary, provenance = read_run_json(folder / "summary.json"), read_run_json(folder / "provenance.json")
    if "tolerances" not in summary or "drive" not in summary:
        raise ReportError(
            f"{folder / 'summary.json'}: written by an older version (no drive or tolerances); run the study again"
        )
    tolerances = summary["tolerances"]
    try:
        loaded = [name for name, _, _ in LOADED_FIGURES] if "load" in summary else []
        samples = pd.read_parquet(
            folder / "samples.parquet",
            columns=["profile_grade", "bore_grade", "fluctuation_percent", "lost_motion_arcmin", *loaded],
        )
    except Exception as error:  # pyarrow raises several kinds on a damaged file
        raise ReportError(
            f"{folder / 'samples.parquet'}: damaged ({type(error).__name__}); run the study again"
        ) from None
    analysis = summary.get("analysis", {})
    reproduction = analysis.get("reproduction")
    appendix = None
    if reproduction:
        frame = pd.DataFrame(reproduction)
        errors = pd.to_numeric(frame["relative_error_percent"], errors="coerce")
        appendix = {
            "rows": reproduction,
            "compared": int(errors.notna().sum()),
            "largest": float(errors.abs().max()),
            "median": float(errors.abs().median()),
        }
    return {
        "summary": summary,
        "provenance": provenance,
        "analysis": analysis,
        "drive_rows": _drive_rows(summary["drive"]),
        "profile_distribution": _describe(tolerances["profile_distribution"]),
        "bore_distribution": _describe(tolerances["bore_distribution"]),
        "tooth_to_tooth": tolerances["tooth_to_tooth"],
        "zones": tolerances["zones_mm"],
        "fits": tolerances.get("fits", {"bore": "H{grade}"}),
        "profile_centred": tolerances.get("profile_zone") == "centred",
        "pin_distribution": _describe(tolerances.get("fits", {}).get("pin_distribution", {"kind": "uniform"})),
        "places": tolerances.get("places", {}),
        "place_distribution": _describe(tolerances.get("places", {}).get("distribution", {"kind": "uniform"})),
        "feature_distributions": {name: _describe(d) for name, d in tolerances.get("distributions", {}).items()},
        "figures": {
            "heatmap": heatmap(summary),
            "cost_yield": cost_yield(summary),
            "distributions": distributions(summary, samples),
            "curves": curves(folder),
            "residuals": residuals(summary),
            "contributions": contributions_chart(summary),
            "twist": twist_curve(summary),
            "pin_loads": pin_loads(summary),
        },
        "appendix": appendix,
        "loaded_limits": LOADED_LIMITS,
        "load": summary.get("load"),
        "loaded_unsolved": sum(c.get("loaded_unsolved") or 0 for c in summary["cells"]),
        "band_names": {
            "fluctuation_percent": "fluctuation",
            "lost_motion_arcmin": "lost-motion",
            **{name: label for name, label, _ in LOADED_LIMITS},
        },
    }


def render_html(folder: Path) -> str:
    return _environment().get_template("report.html").render(**context(folder))


def write_pdf(html: str, target: Path) -> bool:
    """The PDF of the report's HTML by WeasyPrint; False (and a warning) where it cannot run."""
    try:
        with warnings.catch_warnings():  # its notice about an optional font-subsetting library is not ours
            warnings.simplefilter("ignore", DeprecationWarning)
            import weasyprint
    except (ImportError, OSError) as error:  # OSError: the Pango libraries are missing
        log.warning("report.pdf not written: WeasyPrint cannot run here (%s)", str(error).splitlines()[0])
        return False
    logging.getLogger("weasyprint").setLevel(logging.ERROR)
    logging.getLogger("fontTools").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        atomic_write(target, lambda p: weasyprint.HTML(string=html, base_url=str(target.parent)).write_pdf(p))
    return True


def write_report(folder: Path) -> None:
    """``report.html`` and ``report.pdf`` of a run folder, from its stored results."""
    html = render_html(folder)
    write_text(folder / "report.html", html)
    write_pdf(html, folder / "report.pdf")


def write_sweep_page(out: Path, record: dict) -> Path:
    """``out/<study>-sweep.html``, a sweep's page (:mod:`montecarlo.run.sweep`): every
    combination run, the chosen one."""
    from ..mc.study import SWEPT

    path = out / f"{record['study']}-sweep.html"
    labels = {name: label for name, (label, _) in SWEPT.items()}
    write_text(path, _environment().get_template("sweep.html").render(record=record, labels=labels))
    return path


def write_index(out: Path) -> None:
    """``<out>/index.html``: every run folder with its date, answer, yield and status."""
    runs = []
    for folder in sorted(p for p in out.iterdir() if p.is_dir() and (p / "study.toml").exists()):
        provenance = folder / "provenance.json"
        summary_path = folder / "summary.json"
        status = "complete" if provenance.exists() else "incomplete"
        entry = {
            "name": folder.name,
            "title": folder.name,
            "finished": None,
            "recommendation": "",
            "yield": "",
            "status": status,
            "link": None,
        }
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
    sweeps = []
    for path in sorted(out.glob("*-sweep.json")):
        try:
            record = json.loads(path.read_text())
            chosen = record.get("chosen")
            sweeps.append({"title": record["title"], "name": record["study"], "link": path.with_suffix(".html").name,
                           "answer": chosen["run"] if chosen else "none reaches the target",
                           "runs": len(record["visits"])})  # fmt: skip
        except (OSError, ValueError, KeyError, TypeError):  # a foreign or broken file: left out
            continue
    write_text(out / "index.html", _environment().get_template("index.html").render(runs=runs, sweeps=sweeps))
