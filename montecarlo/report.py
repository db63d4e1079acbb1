"""Reports of a run: HTML (jinja2, every user string escaped), its PDF (WeasyPrint), the index.

The report is made from the files of a run folder alone (``summary.json``,
``provenance.json``, ``samples.parquet``, ``curves.parquet``, ``study.toml``), so
``montecarlo report RUN_DIR`` rebuilds it without solving anything. Figures are
matplotlib SVG, inline in the HTML (and so vector in the PDF); text stays text in them.
"""

from __future__ import annotations

import io
import json
import logging
import math
import warnings
from importlib import resources
from pathlib import Path

import jinja2
import numpy as np
import pandas as pd
from markupsafe import Markup

from .errors import InputError
from .files import atomic_write, write_text

log = logging.getLogger("montecarlo")
LIMIT_COLOUR, FOCUS_COLOUR = "#b71c1c", "#1b5e20"


class ReportError(InputError):
    """The folder is not a run folder the report can be made from."""


def _template(name: str) -> str:
    """A template's text: installed as ``montecarlo.templates``, or ``templates/`` of a checkout."""
    try:
        return resources.files("montecarlo.templates").joinpath(name).read_text(encoding="utf-8")
    except ModuleNotFoundError:  # running from a source tree, where templates/ sits beside the package
        return (Path(__file__).resolve().parent.parent / "templates" / name).read_text(encoding="utf-8")


def _num(value, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; "–" for none, "∞" for unbounded."""
    if value is None:
        return "–"
    if isinstance(value, str):
        return "∞" if value == "inf" else value
    if isinstance(value, float) and math.isinf(value):
        return "∞"
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}"
    return f"{value:.{digits}g}"


def _pct(value, digits: int = 1) -> str:
    """A fraction as a percentage with ``digits`` decimals."""
    if value is None:
        return "–"
    return f"{100 * value:.{digits}f} %"


def _relative_percent(value) -> str:
    """A relative difference as a percentage, two significant digits; "∞" for unbounded."""
    if value is None:
        return "–"
    if isinstance(value, str) or math.isinf(value):
        return "∞"
    return f"{100 * value:.2g} %"


def _environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FunctionLoader(_template), autoescape=True, undefined=jinja2.StrictUndefined)
    env.filters["num"] = _num
    env.filters["pct"] = _pct
    env.filters["relpct"] = _relative_percent
    env.filters["um"] = lambda mm: "–" if mm is None else _micrometres(mm)
    return env


# --------------------------------------------------------------------------- figures


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams.update(
        {"svg.fonttype": "none", "font.family": "sans-serif", "font.size": 9, "svg.hashsalt": "montecarlo"}
    )
    from matplotlib.figure import Figure

    return Figure


def _svg(figure) -> Markup:
    """Inline SVG of a figure (no XML prolog, no fixed size: it scales with the page)."""
    buffer = io.StringIO()
    figure.savefig(buffer, format="svg", bbox_inches="tight", metadata={"Date": None})
    text = buffer.getvalue()
    text = text[text.index("<svg") :]
    # Width and height in pt make the figure a fixed size; the viewBox keeps its shape.
    head, rest = text.split(">", 1)
    head = " ".join(p for p in head.split(" ") if not p.startswith(("width=", "height=")))
    return Markup(head + ' preserveAspectRatio="xMidYMid meet">' + rest)  # our own SVG: no user text in it


def _grade_label(g) -> str:
    return f"IT{g}"


def heatmap(summary: dict) -> Markup:
    """Yield (lower confidence bound) over profile × bore grade, the recommendation boxed."""
    Figure = _pyplot()
    cells = summary["cells"]
    profiles = sorted({c["profile_grade"] for c in cells})
    bores = sorted({c["bore_grade"] for c in cells})
    grid = np.full((len(profiles), len(bores)), np.nan)
    for c in cells:
        grid[profiles.index(c["profile_grade"]), bores.index(c["bore_grade"])] = c["yield"]
    fig = Figure(figsize=(1.4 + 0.9 * len(bores), 1.2 + 0.6 * len(profiles)))
    ax = fig.add_subplot()
    image = ax.imshow(grid * 100, cmap="RdYlGn", vmin=0, vmax=100, aspect="auto", origin="lower")
    for (i, j), value in np.ndenumerate(grid):
        if np.isfinite(value):
            ax.text(j, i, f"{100 * value:.0f}", ha="center", va="center", fontsize=8)
    chosen = summary.get("recommended")
    if chosen:
        from matplotlib.patches import Rectangle

        i, j = profiles.index(chosen["profile_grade"]), bores.index(chosen["bore_grade"])
        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="black", linewidth=2.5))
    ax.set_xticks(range(len(bores)), [_grade_label(b) for b in bores])
    ax.set_yticks(range(len(profiles)), [_grade_label(p) for p in profiles])
    ax.set_xlabel("bore grade")
    ax.set_ylabel("profile grade")
    ax.set_title("Yield [%] per grade combination (box: recommended)")
    fig.colorbar(image, ax=ax, label="yield [%]")
    return _svg(fig)


def cost_yield(summary: dict) -> Markup:
    """Cost against the yield's lower bound, with the Pareto set joined and the target drawn."""
    Figure = _pyplot()
    cells = summary["cells"]
    front = {tuple(p) for p in summary.get("analysis", {}).get("pareto", [])}
    fig = Figure(figsize=(6.0, 3.6))
    ax = fig.add_subplot()
    ax.scatter(
        [c["cost"] for c in cells],
        [100 * c["yield_ci_low"] for c in cells],
        s=18,
        color="#607d8b",
        label="grade combination",
    )
    line = sorted((c for c in cells if (c["profile_grade"], c["bore_grade"]) in front), key=lambda c: c["cost"])
    if line:
        ax.plot(
            [c["cost"] for c in line],
            [100 * c["yield_ci_low"] for c in line],
            "-o",
            color="#1565c0",
            markersize=4,
            label="Pareto set",
        )
        for c in line:
            ax.annotate(
                f"IT{c['profile_grade']}/IT{c['bore_grade']}",
                (c["cost"], 100 * c["yield_ci_low"]),
                textcoords="offset points",
                xytext=(4, -10),
                fontsize=7,
            )
    ax.axhline(100 * summary["limits"]["target_yield"], color=LIMIT_COLOUR, linestyle="--", label="target")
    chosen = summary.get("recommended")
    if chosen:
        ax.scatter(
            [chosen["cost"]],
            [100 * chosen["yield_ci_low"]],
            s=90,
            facecolors="none",
            edgecolors="black",
            linewidths=2,
            label="recommended",
        )
    ax.set_xlabel("relative cost")
    ax.set_ylabel("yield, lower confidence bound [%]")
    ax.set_title("Cost against yield")
    ax.legend(fontsize=7, loc="lower right")
    return _svg(fig)


def distributions(summary: dict, samples: pd.DataFrame) -> list[dict]:
    """Histograms of fluctuation and lost motion for the focus combination and its neighbours."""
    Figure = _pyplot()
    focus = tuple(summary.get("analysis", {}).get("focus") or ())
    if not focus:
        return []
    pg, bg = focus
    present = set(map(tuple, samples[["profile_grade", "bore_grade"]].drop_duplicates().to_numpy().tolist()))
    combos = [c for c in [(pg, bg), (pg - 1, bg), (pg + 1, bg), (pg, bg - 1), (pg, bg + 1)] if c in present]
    figures = []
    limits = summary["limits"]
    for name, label, limit in (
        ("fluctuation_percent", "transmission-ratio fluctuation [%]", limits["fluctuation_percent"]),
        ("lost_motion_arcmin", "lost motion [arcmin]", limits["lost_motion_arcmin"]),
    ):
        values = samples[name].to_numpy(dtype=float)
        if not np.isfinite(values).any():
            continue
        fig = Figure(figsize=(6.4, 3.4))
        ax = fig.add_subplot()
        finite = values[np.isfinite(values)]
        bins = np.linspace(0.0, max(np.quantile(finite, 0.999), limit or 0.0) * 1.05, 50)
        unbounded = 0
        for k, (p, b) in enumerate(combos):
            rows = samples[(samples["profile_grade"] == p) & (samples["bore_grade"] == b)][name].to_numpy(dtype=float)
            unbounded += int(np.isinf(rows).sum())
            ax.hist(
                np.clip(rows[np.isfinite(rows)], bins[0], bins[-1]),
                bins=bins,
                histtype="step",
                linewidth=2.2 if k == 0 else 1.0,
                label=f"IT{p}/IT{b}" + (" (recommended)" if k == 0 else ""),
            )
        if limit is not None:
            ax.axvline(limit, color=LIMIT_COLOUR, linestyle="--", label=f"limit {limit:g}")
        ax.set_xlabel(label)
        ax.set_ylabel("samples")
        ax.set_title(f"Distribution of {label.split(' [')[0]}")
        ax.legend(fontsize=7)
        alt = (
            f"Histogram of {label} for "
            + ", ".join(f"IT{p}/IT{b}" for p, b in combos)
            + (f", limit {limit:g}" if limit is not None else "")
        )
        note = f"{unbounded} sample(s) with unbounded fluctuation are not drawn." if unbounded else ""
        figures.append({"svg": _svg(fig), "alt": alt, "note": note})
    return figures


def curves(folder: Path) -> Markup | None:
    """Transmission ratio and transmission error of the worst sample and the uniform worst case."""
    path = folder / "curves.parquet"
    if not path.exists():
        return None
    data = pd.read_parquet(path)
    Figure = _pyplot()
    fig = Figure(figsize=(6.4, 5.0))
    top, bottom = fig.subplots(2, 1, sharex=True)
    for name, group in data.groupby("curve", sort=False):
        ratio = group["ratio"].to_numpy(dtype=float)
        ratio = np.where(np.isfinite(ratio), ratio, np.nan)
        top.plot(group["input_angle_deg"], ratio, linewidth=0.8, label=name)
        bottom.plot(group["input_angle_deg"], group["te_arcsec"], linewidth=0.8, label=name)
    top.set_ylabel("i / i0 [-]")
    top.set_title("Transmission ratio and transmission error over one input turn")
    top.legend(fontsize=7)
    bottom.set_ylabel("transmission error [arcsec]")
    bottom.set_xlabel("input angle φ1 [°]")
    return _svg(fig)


def residuals(summary: dict) -> Markup | None:
    """Residuals of the fitted Δφ surface against the fitted value."""
    surfaces = summary.get("analysis", {}).get("surfaces", {})
    if "dphi" not in surfaces or not surfaces.get("grid"):
        return None
    grid = pd.DataFrame(surfaces["grid"])
    a = surfaces["dphi"]["coefficients"]["a"]["value"]
    b = surfaces["dphi"]["coefficients"]["b"]["value"]
    fitted = a * grid["bore_error_mm"] + b * grid["bore_error_mm"] * grid["profile_error_mm"]
    Figure = _pyplot()
    fig = Figure(figsize=(6.0, 3.0))
    ax = fig.add_subplot()
    ax.scatter(fitted * 1e3, (grid["dphi_rad"] - fitted) * 1e6, s=14, color="#1565c0", label="this fit")
    paper = surfaces.get("paper")
    if paper:
        printed = paper["a"] * grid["bore_error_mm"] + paper["b"] * grid["bore_error_mm"] * grid["profile_error_mm"]
        ax.scatter(
            fitted * 1e3,
            (grid["dphi_rad"] - printed) * 1e6,
            s=14,
            marker="x",
            color="#ef6c00",
            label="paper's printed equation",
        )
    ax.axhline(0, color="black", linewidth=0.6)
    ax.set_xlabel("fitted Δφ [mrad]")
    ax.set_ylabel("exact − fitted [µrad]")
    ax.set_title("Residuals of the Δφ surface")
    ax.legend(fontsize=7)
    return _svg(fig)


# --------------------------------------------------------------------------- the report


def _describe(distribution) -> str:
    if distribution.kind == "normal":
        text = f"normal, truncated to the zone, cp = {distribution.cp:g}"
        return text + (f", cpk = {distribution.cpk:g}" if distribution.cpk is not None else ", centred")
    if distribution.kind == "empirical":
        return f"empirical ({len(distribution.fractions)} measured fractions, resampled)"
    if distribution.kind == "worst":
        return "every feature at its zone limit (the paper's worst case)"
    return "uniform over the zone"


def _study(folder: Path):
    from .study import load_study

    return load_study(folder / "study.toml")


def _micrometres(mm: float) -> str:
    """``mm`` in µm to 3 digits; round-off below 1 pm shows as 0."""
    return "0 µm" if abs(mm) < 1e-9 else f"{1000 * mm:.3g} µm"


def _drive_rows(study) -> list[tuple[str, str]]:
    drive = study.drive
    rows = [("lobes z1 / ring pins z2", f"{drive.z1} / {drive.ring_pins}"), ("reduction ratio i0", f"{drive.z1}")]
    if drive.module is not None:
        rows.append(("module m", f"{drive.module:g} mm"))
    rows += [
        ("ring-pin circle radius R", f"{drive.pin_circle_radius:.4g} mm"),
        ("eccentricity e", f"{drive.eccentricity:.4g} mm"),
        ("ring-pin radius rp", f"{drive.pin_radius:.4g} mm"),
        ("pitch diameter (profile tolerance size)", f"{drive.pitch_diameter:.4g} mm"),
    ]
    if drive.output is not None:
        o = drive.output
        rows += [
            ("output pins N_cs × diameter d_cs", f"{o.output_pins} × {o.output_pin_diameter:g} mm"),
            ("bolt circle D", f"{o.bolt_circle_diameter:g} mm"),
            ("bore diameter d_p (bore tolerance size)", f"{o.bore_diameter:g} mm"),
            ("designed radial bore clearance", _micrometres(drive.designed_bore_clearance)),
        ]
    if study.profile_modification:
        rows.append(("designed profile modification", f"{1000 * study.profile_modification:.3g} µm"))
    return rows


def _json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as error:
        raise ReportError(f"{path}: damaged ({error}); run the study again") from None
    if not isinstance(value, dict):
        raise ReportError(f"{path}: damaged (not a JSON object); run the study again")
    return value


def context(folder: Path) -> dict:
    """Everything the template needs, read from a run folder."""
    for name in ("summary.json", "provenance.json", "study.toml", "samples.parquet"):
        if not (folder / name).exists():
            raise ReportError(f"{folder}: no {name}; not a finished run folder (run the study first)")
    summary, provenance = _json(folder / "summary.json"), _json(folder / "provenance.json")
    study = _study(folder)
    try:
        samples = pd.read_parquet(
            folder / "samples.parquet",
            columns=["profile_grade", "bore_grade", "fluctuation_percent", "lost_motion_arcmin"],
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
        "drive_rows": _drive_rows(study),
        "profile_distribution": _describe(study.profile_distribution),
        "bore_distribution": _describe(study.bore_distribution),
        "tooth_to_tooth": study.tooth_to_tooth,
        "zones": {f"{p}-{b}": study.zones(p, b) for p in study.profile_grades for b in study.bore_grades},
        "figures": {
            "heatmap": heatmap(summary),
            "cost_yield": cost_yield(summary),
            "distributions": distributions(summary, samples),
            "curves": curves(folder),
            "residuals": residuals(summary),
        },
        "appendix": appendix,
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
    write_text(out / "index.html", _environment().get_template("index.html").render(runs=runs))
