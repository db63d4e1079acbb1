"""The report's figures as inline SVG (matplotlib): yields, cost against yield, the
distributions of the figures, ratio and TE curves, fit residuals.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pandas as pd
from markupsafe import Markup

LIMIT_COLOUR, FOCUS_COLOUR = "#b71c1c", "#1b5e20"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams.update(
        {"svg.fonttype": "none", "font.family": "sans-serif", "font.size": 10, "svg.hashsalt": "montecarlo"}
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


def grade_label(g) -> str:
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
            ax.text(j, i, f"{100 * value:.0f}", ha="center", va="center", fontsize=9)
    chosen = summary.get("recommended")
    if chosen:
        from matplotlib.patches import Rectangle

        i, j = profiles.index(chosen["profile_grade"]), bores.index(chosen["bore_grade"])
        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="black", linewidth=2.5))
    ax.set_xticks(range(len(bores)), [grade_label(b) for b in bores])
    ax.set_yticks(range(len(profiles)), [grade_label(p) for p in profiles])
    ax.set_xlabel("bore grade")
    ax.set_ylabel("profile grade")
    ax.set_title("Yield [%] per grade combination (box: recommended)")
    fig.colorbar(image, ax=ax, label="yield [%]")
    return _svg(fig)


def _labels(ax, points: list[tuple[str, float, float]]) -> int:
    """Label each point beside it, on the first side where the label overlaps neither a label
    already placed nor the legend, inside the axes if it can (the Pareto set's points can lie
    close together: IT7/IT7 and IT6/IT8 of the Quick start are 0.24 apart in cost and 1.2 % in
    yield). A point with no free side stays unlabelled (a row of combinations at no yield);
    returns how many."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    # Below right, right, above right of the point, then the same on its left [pt], with the alignment.
    sides = [((4, -10), "left"), ((6, -3), "left"), ((4, 5), "left"), ((-4, -10), "right"), ((-6, -3), "right"),
             ((-4, 5), "right")]  # fmt: skip
    renderer = FigureCanvasAgg(ax.figure).get_renderer()  # the labels' sizes, as drawn
    ax.figure.draw(renderer)  # the axes' limits and layout as they will be: every other artist is in
    frame = ax.get_window_extent(renderer)
    placed = [ax.get_legend().get_window_extent(renderer)] if ax.get_legend() else []
    unlabelled = 0
    for text, x, y in points:
        chosen = None  # the first free side inside the axes, else the first free one
        for offset, align in sides:
            label = ax.annotate(text, (x, y), textcoords="offset points", xytext=offset, fontsize=9, ha=align)
            box = label.get_window_extent(renderer)  # a line high: it has its own leading
            if any(box.overlaps(other) for other in placed):
                label.remove()
                continue
            inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
            if chosen is None or inside:
                if chosen is not None:
                    chosen[0].remove()
                chosen = (label, box)
            else:
                label.remove()
            if inside:
                break
        if chosen is None:
            unlabelled += 1
        else:
            placed.append(chosen[1])
    return unlabelled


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
    ax.legend(fontsize=9, loc="lower right")
    _labels(ax, [(f"IT{c['profile_grade']}/IT{c['bore_grade']}", c["cost"], 100 * c["yield_ci_low"]) for c in line])
    return _svg(fig)


LOADED_FIGURES = (
    ("loaded_lost_motion_arcmin", "lost motion at ±test torque [arcmin]", "arcmin"),
    ("torsional_stiffness_nm_per_arcmin", "torsional stiffness [N·m/arcmin]", "N·m/arcmin"),
    ("loaded_te_pp_arcsec", "transmission error at rated torque [arcsec]", "arcsec"),
)


def distributions(summary: dict, samples: pd.DataFrame) -> list[dict]:
    """Histograms of fluctuation and lost motion (and, under load, of the catalogue's
    figures) for the focus combination and its neighbours."""
    Figure = _pyplot()
    focus = tuple(summary.get("analysis", {}).get("focus") or ())
    if not focus:
        return []
    pg, bg = focus
    present = set(map(tuple, samples[["profile_grade", "bore_grade"]].drop_duplicates().to_numpy().tolist()))
    combos = [c for c in [(pg, bg), (pg - 1, bg), (pg + 1, bg), (pg, bg - 1), (pg, bg + 1)] if c in present]
    figures = []
    limits = summary["limits"]
    shown_figures = [
        ("fluctuation_percent", "transmission-ratio fluctuation [%]", "%", limits["fluctuation_percent"]),
        ("lost_motion_arcmin", "lost motion [arcmin]", "arcmin", limits["lost_motion_arcmin"]),
    ]
    if "load" in summary:  # the catalogue's figures, against their limits where the study sets them
        shown_figures += [
            (name, label, unit, limits.get(name)) for name, label, unit in LOADED_FIGURES if name in samples
        ]
    least = set(limits.get("least", ()))
    for name, label, unit, limit in shown_figures:
        groups = {
            (p, b): samples[(samples["profile_grade"] == p) & (samples["bore_grade"] == b)][name].to_numpy(dtype=float)
            for p, b in combos
        }
        shown = np.concatenate(list(groups.values()))
        finite = shown[np.isfinite(shown)]
        if finite.size == 0:
            continue
        fig = Figure(figsize=(6.4, 4.8))
        ax = fig.add_axes((0.11, 0.38, 0.86, 0.54))  # room below for the legend
        # The shown combinations' own range (not the whole run's); a sample beyond it is
        # counted in the note rather than piled into the last bin.
        high, low = float(np.quantile(finite, 0.995)), float(np.quantile(finite, 0.005))
        # The limit on the axis unless it lies more than ten times beyond the samples: there
        # they would fill five of the fifty bins (and a limit of 1e308 overflowed the axis).
        on_axis = limit is not None and limit < 1e300 and (high <= 0 or limit <= 10 * high)
        on_axis = on_axis and (name not in least or low <= 0 or limit >= low / 10)
        top = max(high, limit if on_axis else 0.0) * 1.08 or 1.0
        # From 0, or for a least value (the stiffness, far from 0) from just below the lower of
        # its smallest values and its limit.
        bottom = 0.0 if name not in least else min(low, limit if on_axis else np.inf) * 0.95
        bins = np.linspace(bottom, top, 50)
        beyond_axis = 0
        for k, ((p, b), rows) in enumerate(groups.items()):
            inside = rows[np.isfinite(rows) & (rows <= top) & (rows >= bottom)]
            beyond_axis += int(rows.size - inside.size)
            if limit is None or not rows.size:
                share = None
            else:  # ∞ and unsolved (NaN) count as failing
                share = float(np.mean(~(rows >= limit))) if name in least else float(np.mean(~(rows <= limit)))
            side = "below the least value" if name in least else "beyond the limit"
            tag = f", {100 * share:.1f} % {side}" if share is not None else ""
            ax.hist(
                inside,
                bins=bins,
                histtype="step",
                linewidth=2.2 if k == 0 else 1.0,
                label=f"IT{p}/IT{b}" + (" (recommended)" if k == 0 and summary.get("recommended") else "") + tag,
            )
        kind = "least value" if name in least else "limit"
        if on_axis:
            ax.axvline(limit, color=LIMIT_COLOUR, linestyle="--", label=f"{kind.split()[0]} {limit:g} {unit}")
        ax.set_xlim(bottom, top)
        ax.set_xlabel(label)
        ax.set_ylabel("samples")
        ax.set_title(f"Distribution of {label.split(' [')[0]}")
        ax.legend(fontsize=9, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
        alt = (
            f"Histogram of {label} for "
            + ", ".join(f"IT{p}/IT{b}" for p, b in combos)
            + (f", {kind} {limit:g} {unit}" if limit is not None else "")
        )
        why = (
            "unbounded fluctuation or past the shown range" if name == "fluctuation_percent" else "past the shown range"
        )
        counted = "; the shares beyond the limit count them" if limit is not None else ""
        note = f"{beyond_axis} sample(s) lie beyond the axis ({why}){counted}." if beyond_axis else ""
        if limit is not None and not on_axis:
            note = f"{note} The {kind} {limit:g} {unit} lies far off the axis.".strip()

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
    top.legend(fontsize=9)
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
    ax.legend(fontsize=9)
    return _svg(fig)


SOBOL_LABELS = {
    "fluctuation_percent": "fluctuation",
    "lost_motion_arcmin": "lost motion",
    "loaded_lost_motion_arcmin": "lost motion under load",
    "fails_a_limit": "failing a limit",
}


def contributions_chart(summary: dict) -> Markup | None:
    """Total Sobol' index of each feature group for each figure, with its 95 % interval."""
    sobol = summary.get("analysis", {}).get("sobol")
    if not sobol:
        return None
    Figure = _pyplot()
    metrics = [m for m, v in sobol["metrics"].items() if v]
    groups = sobol["groups"]
    # One panel a figure, the feature groups as rows: readable however many groups a study has.
    fig = Figure(figsize=(6.4, 1.8 + 0.4 * len(groups)))
    axes = fig.subplots(1, len(metrics), sharey=True, squeeze=False)[0]
    y = np.arange(len(groups))[::-1]
    for ax, m in zip(axes, metrics, strict=True):
        rows = [sobol["metrics"][m][g] for g in groups]
        total = np.array([r["total"] for r in rows])
        conf = np.array([r["total_conf"] for r in rows])
        first = np.array([r["first"] for r in rows])
        ax.barh(y, np.clip(total, 0, None), xerr=conf, color="#90a4ae", label="total (with interactions)")
        ax.plot(np.clip(first, 0, None), y, "o", color=FOCUS_COLOUR, label="alone (first order)")
        ax.set_xlim(0.0, 1.1)  # shares; an estimate past 1 is noise, its interval shows how much
        ax.set_title(SOBOL_LABELS.get(m, m), fontsize=10)
        ax.set_xlabel("share [-]", fontsize=10)
        ax.set_xticks([0.0, 0.5, 1.0])
    axes[0].set_yticks(y, groups)
    fig.suptitle(f"Where the spread comes from, IT{sobol['combination'][0]}/IT{sobol['combination'][1]}")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=10, loc="lower center", ncol=2, frameon=False)
    fig.tight_layout(rect=(0.0, 0.07, 1.0, 1.0))
    return _svg(fig)


def twist_curve(summary: dict) -> Markup | None:
    """The twist curve of one drive (output angle against output torque, input held) with
    the catalogue's readings: lost motion between ±T_test, stiffness between T_r/2 and T_r."""
    view = summary.get("analysis", {}).get("loaded")
    if not view:
        return None
    Figure = _pyplot()
    fig = Figure(figsize=(6.4, 4.4))
    ax = fig.add_axes((0.12, 0.14, 0.84, 0.76))
    torque, angle = np.asarray(view["torque_nm"]), np.asarray(view["twist_arcmin"])
    half = torque.size // 2
    ax.plot(angle[half:], torque[half:], color="#0d47a1", linewidth=1.8, label="loading forwards")
    ax.plot(angle[:half], torque[:half], color="#0d47a1", linewidth=1.8, linestyle="-.", label="loading backwards")
    test, rated = view["test_torque_nm"], view["rated_torque_nm"]
    low, high = view["twist_at_test_arcmin"]
    ax.plot([low, high], [-test, test], "o", color=LIMIT_COLOUR,
            label=f"lost motion {view['lost_motion_here_arcmin']:.3g} arcmin at ±{test:g} N·m")  # fmt: skip
    a, b = view["twist_at_half_and_rated_arcmin"]
    ax.plot([a, b], [rated / 2, rated], "s-", color=FOCUS_COLOUR,
            label=f"stiffness here {view['stiffness_here_nm_per_arcmin']:.3g} N·m/arcmin (T_r/2 to T_r)")  # fmt: skip
    ax.axhline(0.0, color="#9e9e9e", linewidth=0.6)
    ax.axvline(0.0, color="#9e9e9e", linewidth=0.6)
    ax.set_xlabel("output twist [arcmin] (input held)")
    ax.set_ylabel("output torque [N·m]")
    ax.set_title(f"Twist curve at input angle {view['input_angle_deg']:.1f}°")
    ax.legend(fontsize=9, loc="upper left", frameon=False)
    return _svg(fig)


def pin_loads(summary: dict) -> Markup | None:
    """The ring-pin forces at rated torque around the ring, where the largest one occurs."""
    view = summary.get("analysis", {}).get("loaded")
    if not view:
        return None
    loads = view["pin_loads"]
    Figure = _pyplot()
    fig = Figure(figsize=(6.4, 3.4))
    ax = fig.add_axes((0.11, 0.17, 0.86, 0.7))
    angle, force = np.asarray(loads["pin_angle_deg"]), np.asarray(loads["force_n"])
    step = 360.0 / max(angle.size, 1)
    ax.bar(angle, force, width=0.8 * step, color="#0d47a1")
    ax.set_xlim(-step, 360.0)
    ax.set_xticks(np.arange(0, 361, 45))
    ax.set_xlabel("ring pin position around the ring [°]")
    ax.set_ylabel("contact force [N]")
    ax.set_title(
        f"Pin loads at {view['rated_torque_nm']:g} N·m, input at {loads['input_angle_deg']:.1f}°: "
        f"{loads['carrying']} pins carry, largest {force.max():,.0f} N"
    )
    return _svg(fig)
