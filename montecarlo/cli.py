"""Command line: ``montecarlo evaluate | reproduce | bench``.

Exit codes: 0 done, 2 bad input (one line on stderr, nothing written), 3 internal error.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from . import __version__

EXIT_OK, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, as for every bad input
        self.exit(EXIT_BAD_INPUT, f"montecarlo: {message} (see 'montecarlo {self.prog.split()[-1]} --help')\n")


def _whole(minimum: int, maximum: int | None = None):
    """An argparse type: a whole number in ``[minimum, maximum]``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < minimum or (maximum is not None and value > maximum):
            bound = f"between {minimum:,} and {maximum:,}" if maximum is not None else f"at least {minimum:,}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {value:,}")
        return value

    return parse


def _real(minimum: float, inclusive: bool):
    """An argparse type: a finite number above (or at) ``minimum``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(value) or value < minimum or (value == minimum and not inclusive):
            raise argparse.ArgumentTypeError(f"must be a finite number {'≥' if inclusive else '>'} {minimum:g}")
        return value

    return parse


_positive = _real(0.0, inclusive=False)
_nonnegative = _real(0.0, inclusive=True)
_positive_int = _whole(4)  # grid points per pitch
_count = _whole(1, 10_000_000)
_seed = _whole(0)


EVALUATE_COLUMNS = """\
input columns (one row per drive; units in the names):
  z1                         lobes of the disc (ring pins z1 + 1)
  module_mm, addendum_factor, pin_factor
                             the module form, or instead the direct form:
  pin_circle_radius_mm, eccentricity_mm, pin_radius_mm
  profile_error_mm           inward offset of every lobe [mm] (negative: material added)
  ring_pin_error_mm          how much every ring pin's radius falls short [mm], default 0;
                             with profile_error_mm not negative (docs/model.md §2.3)
  output_pins, output_pin_diameter_mm, bolt_circle_diameter_mm, bore_diameter_mm
                             the output mechanism (all four, or none)
  bore_error_mm              radial clearance of every bore beyond nominal [mm], default 0
  output_pin_error_mm        how much every output pin's radius falls short [mm], default 0;
                             with bore_error_mm not negative
  pin_circle_error_mm        how much larger the ring pins' circle's radius is [mm], default 0
  eccentricity_error_mm      the as-built eccentricity less the designed one [mm], default 0
  bore_circle_error_mm       how much larger the radius of the bores' circle on the disc is
  bolt_circle_error_mm       and of the output pins' circle on the flange [mm], default 0
                             (docs/model.md §2.4: the disc's profile stays the designed one;
                             a pin circle smaller, or an eccentric longer, needs profile
                             modification, bores and pins apart need bore clearance;
                             phi0_rad and dphi_rad are empty on rows with places)
  rated_torque_nm, face_width_mm
                             the load [N·m, mm] (docs/model.md §8); with them, optionally
  test_torque_nm             [N·m], default 3 % of rated
  contact_law                hertz (default) or linear
  contact_stiffness_n_per_mm [N/mm], linear law only
  youngs_modulus_mpa, poisson_ratio
                             [MPa, -], default steel: 210000, 0.3
output columns (the input's, then):
  fluctuation_percent [%], te_pp_arcsec [arcsec], phi0_rad [rad], dphi_rad [rad],
  lost_motion_arcmin [arcmin]; with load columns also loaded_lost_motion_arcmin
  [arcmin], torsional_stiffness_nm_per_arcmin [N·m/arcmin], loaded_te_pp_arcsec
  [arcsec], max_pin_force_n [N], pins_in_contact_min, pins_in_contact_max
"""

RUN_KEYS = """\
study file keys (TOML; units in the names; README "Studies" for the whole list):
  [study]       name, title, seed, samples (per grade combination), until_decided
                (true: more samples where undecided), max_samples (its cap)
  [drive]       z1, module_mm, addendum_factor, pin_factor (or pin_circle_radius_mm,
                eccentricity_mm, pin_radius_mm); output_pins, output_pin_diameter_mm,
                bolt_circle_diameter_mm, bore_diameter_mm; profile_modification_mm
  [tolerances]  profile_grades, bore_grades (ISO 286 IT grades), distribution, cp, cpk,
                tooth_to_tooth (0-1), bore_distribution, empirical_profile,
                empirical_bore (CSV of fractions), sampling (random or sobol);
                profile_zone (removed, or centred: added or removed); ISO 286 classes:
                bore_fit ("H{grade}", "G{grade}" or "H7"), output_pin_fit ("g6"),
                ring_pin_fit ("h5"), pin_distribution (docs/model.md §6.6); places
                (§6.7): pin_position_mm (ISO 1101 zone's diameter), pin_circle_fit
                ("js6"), eccentricity_tolerance_mm (e ± t), bore_position_mm,
                output_pin_position_mm, bolt_circle_fit, place_distribution (uniform
                or normal); each feature's own distribution ("normal" or { kind =
                "normal", cp = 1.33 }): ring_pin_distribution,
                output_pin_distribution, pin_position_distribution,
                pin_circle_distribution, eccentricity_distribution,
                bore_position_distribution, output_pin_position_distribution,
                bolt_circle_distribution; swept beside the profile and the bores
                (§6.8): ring_pin_grades (ring_pin_fit "h{grade}"),
                output_pin_grades, pin_position_grades, bore_position_grades,
                eccentricity_grades, pin_circle_grades (pin_circle_fit "js{grade}"),
                output_pin_position_grades, bolt_circle_grades
  [load]        optional, the loaded drive: rated_torque_nm, face_width_mm, test_torque_nm
                (default 3 % of rated), contact_law (hertz or linear),
                contact_stiffness_n_per_mm (linear), youngs_modulus_mpa, poisson_ratio
  [limits]      fluctuation_percent [%], lost_motion_arcmin [arcmin], target_yield (0-1),
                confidence (0-1); with a [load]: loaded_lost_motion_arcmin [arcmin],
                loaded_te_pp_arcsec [arcsec], torsional_stiffness_nm_per_arcmin (least)
  [cost]        profile, bore and each swept feature (ring_pin, output_pin,
                pin_position, bore_position, eccentricity, pin_circle,
                output_pin_position, bolt_circle): IT grade -> relative cost
writes <out>/<name>/: report.html, report.pdf, summary.json, samples.parquet,
results.parquet, curves.parquet, provenance.json, study.toml; and <out>/index.html
"""

REPORT_FILES = """\
reads from each run folder: summary.json (the study as run, its cells and answer),
provenance.json, samples.parquet (the figures of every sample) and, where there is one,
curves.parquet; writes report.html and report.pdf there
"""


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="montecarlo", description="Tolerance grades for cycloidal drives.")
    parser.add_argument("--version", action="version", version=f"montecarlo {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    raw = argparse.RawDescriptionHelpFormatter
    evaluate = commands.add_parser(
        "evaluate", help="solve a CSV of drives, one row per case", epilog=EVALUATE_COLUMNS, formatter_class=raw
    )
    evaluate.add_argument("cases", type=Path, help="input CSV (columns below)")
    evaluate.add_argument("-o", "--output", type=Path, required=True, help="output CSV")
    evaluate.add_argument("--angles-per-pitch", type=_positive_int, default=48, help="grid per pin pitch (default 48)")

    reproduce = commands.add_parser("reproduce", help="recompute the seed paper's Tables 9–13")
    reproduce.add_argument(
        "-o",
        "--output",
        type=Path,
        default=Path("reports/reproduce.csv"),
        help="CSV of every cell (default reports/reproduce.csv)",
    )
    reproduce.add_argument("--angles-per-pitch", type=_positive_int, default=48)

    run = commands.add_parser(
        "run", help="run studies (files or folders of *.toml) into report folders", epilog=RUN_KEYS, formatter_class=raw
    )
    run.add_argument("studies", nargs="+", type=Path, help="study files or folders holding them")
    run.add_argument("--out", type=Path, default=Path("reports"), help="output folder (default reports/)")
    run.add_argument("--samples", type=_count, help="samples per grade combination (overrides the study)")
    run.add_argument("--seed", type=_seed, help="random seed (overrides the study)")
    run.add_argument(
        "--until-decided",
        action="store_true",
        help="adaptive: a combination whose yield interval straddles the target gets more samples (whole blocks of "
        "its own stream) until it is decided or reaches --max-samples (the shipped studies do this by default)",
    )
    run.add_argument(
        "--max-samples", type=_count, help="the cap per combination of an adaptive run (default 8 × samples)"
    )
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="what-if: a study value in place of the file's, checked as the file's (repeatable; e.g. "
        "limits.lost_motion_arcmin=3.5, tolerances.bore_grades=[7,8]); recorded in provenance",
    )
    run.add_argument(
        "--workers",
        type=_count,
        default=1,
        help="worker processes on this machine (default 1; a local Dask cluster where Dask is installed)",
    )
    run.add_argument(
        "--scheduler", metavar="ADDRESS", help="run the chunks on the Dask cluster at ADDRESS (tcp://host:8786)"
    )
    run.add_argument("--chunk-samples", type=_count, default=2500, help="samples per checkpoint (default 2500)")
    run.add_argument(
        "--solver",
        choices=("fast", "exact"),
        default="fast",
        help="fast: the compiled fast path, audited against the exact solver (default); exact: every sample "
        "through the exact solver (about 30 samples/s)",
    )
    run.add_argument("--force", action="store_true", help="run again over a complete run")
    run.add_argument(
        "--if-changed",
        action="store_true",
        help="run a study over its complete run when its inputs changed (an unchanged one prints its stored answer)",
    )
    run.add_argument("--strict", action="store_true", help="exit 1 when a study has no recommendation")
    run.add_argument("--quiet", action="store_true", help="no progress lines")

    report = commands.add_parser(
        "report",
        help="rebuild report.html and report.pdf of run folders from their results",
        epilog=REPORT_FILES,
        formatter_class=raw,
    )
    report.add_argument("runs", nargs="+", type=Path, help="run folders (reports/<study>/)")

    compare = commands.add_parser(
        "compare",
        help="what changed between two runs: study values, the verdict, every combination's yield",
        epilog="reads each folder's summary.json; prints the differences and writes every combination's yield in "
        "both runs, their change [percentage points] and whether each meets its target, to the CSV",
    )
    compare.add_argument("run_a", type=Path, help="the first run folder (reports/<study>/)")
    compare.add_argument("run_b", type=Path, help="the second run folder")
    compare.add_argument(
        "-o", "--output", type=Path, default=Path("compare.csv"), help="CSV of every combination (default compare.csv)"
    )

    allowable = commands.add_parser(
        "allowable", help="allowable bore or profile tolerance for a limit, and the coarsest IT grade"
    )
    allowable.add_argument("--study", type=Path, required=True, help="study file (its drive, distributions, seed)")
    source = allowable.add_mutually_exclusive_group()
    source.add_argument("--profile-grade", type=_whole(1, 18), help="profile IT grade (error IT/2 on every tooth)")
    source.add_argument("--profile-error-mm", type=_nonnegative, help="profile error on every tooth [mm]")
    allowable.add_argument("--bore-grade", type=_whole(1, 18), help="bore IT grade, for the profile under --yield")
    allowable.add_argument("--lost-motion-arcmin", type=_positive, help="lost-motion limit: gives the bore tolerance")
    allowable.add_argument("--dphi-rad", type=_positive, help="Δφ limit (Table 13's convention): the bore tolerance")
    allowable.add_argument("--fluctuation-percent", type=_positive, help="fluctuation limit: the profile tolerance")
    allowable.add_argument(
        "--yield",
        dest="for_yield",
        action="store_true",
        help="also the tolerance for the study's target yield under per-tooth and per-bore errors",
    )
    allowable.add_argument("--samples", type=_whole(50, 100_000), default=400, help="samples for --yield (default 400)")

    profile = commands.add_parser(
        "profile",
        help="the disc to cut as DXF and SVG: profile with its designed modification and a grade's zone, bores, centre",
        epilog="layers: PROFILE (designed edge), PROFILE_ZONE (the zone's inner limit, delta_max further in; a centred "
        "zone's two limits, delta_max/2 either side), BORES (designed diameter), BORES_ZONE (the bore class's largest "
        "clearance, and its smallest where it is not 0), CENTRE; millimetres, the disc's frame",
    )
    profile.add_argument("study", type=Path, help="study file (its drive and profile modification)")
    profile.add_argument("--grade", type=_whole(1, 18), required=True, help="profile IT grade of the zone drawn")
    profile.add_argument(
        "--bore-grade", type=_whole(1, 18), help="bore IT grade (default: the study's one bore grade, else --grade)"
    )
    profile.add_argument(
        "--chord-um", type=_positive, default=0.1, help="largest deviation of a chord from the curve [µm] (default 0.1)"
    )
    profile.add_argument(
        "-o", "--output", type=Path, help="the DXF (default <study name>-IT<grade>.dxf); the SVG beside it"
    )

    bench = commands.add_parser("bench", help="measure the solver's speed")
    bench.add_argument("--repeats", type=int, default=3, help="runs of the timed command (default 3)")
    bench.add_argument(
        "--runs",
        action="store_true",
        help="also whole runs of the Table 1 drive: marginal throughput (4 combinations, 2,000 against 20,000 "
        "samples each) and a 10^6-sample run with the peak memory of its process tree (about 3 minutes)",
    )
    bench.add_argument(
        "--quick-start",
        action="store_true",
        help="also README's Quick start main job from a fresh clone, install included",
    )
    return parser


def _evaluate(args: argparse.Namespace) -> int:
    from .io.cases import evaluate_file

    count = evaluate_file(args.cases, args.output, args.angles_per_pitch)
    print(f"{count} case{'s' if count != 1 else ''} solved -> {args.output}", file=sys.stderr)
    return EXIT_OK


def _reproduce(args: argparse.Namespace) -> int:
    from .io.cases import write_atomically
    from .io.files import output_path
    from .paper.reproduce import COLUMNS, cell_row, format_table, reproduce

    target = output_path(args.output)
    cells = reproduce(args.angles_per_pitch)
    print(format_table(cells))
    write_atomically(target, COLUMNS, (cell_row(c) for c in cells))
    print(f"{len(cells)} cells -> {args.output}", file=sys.stderr)
    return EXIT_OK


def _study_files(paths: Sequence[Path]) -> list[Path]:
    from .errors import StudyError

    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.glob("*.toml"))
            if not found:
                raise StudyError(f"{path}: no *.toml study files in this folder")
            files.extend(found)
        elif path.exists():
            files.append(path)
        else:
            raise StudyError(f"{path}: no such study file or folder")
    return files


def _run(args: argparse.Namespace) -> int:
    import logging

    from .io.study import load_study
    from .report.html import write_index, write_report
    from .run.runner import run_study

    if args.scheduler is not None:
        from .run.cluster import check_address, require_dask

        check_address(args.scheduler)
        require_dask()
    # Every study is read and checked before any is run: a typo stops the batch at once.
    studies = [load_study(path, args.overrides, args.samples) for path in _study_files(args.studies)]
    if args.until_decided or args.max_samples is not None:
        studies = [study.adaptive(args.max_samples) for study in studies]
    names = [s.name for s in studies]
    if len(set(names)) != len(names):
        from .errors import StudyError

        duplicate = next(n for n in names if names.count(n) > 1)
        raise StudyError(f"study.name: {duplicate!r} is used by two study files; run folders would collide")
    log = logging.getLogger("montecarlo")
    if not args.quiet and not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%H:%M:%S"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
    missed, failed = 0, EXIT_OK
    for study in studies:
        if args.seed is not None:
            study = study.replace(seed=args.seed)

        def run(one):
            return run_study(
                one, args.out, workers=args.workers, force=args.force, if_changed=args.if_changed,
                chunk_samples=args.chunk_samples, progress=log.info, report=write_report, scheduler=args.scheduler,
                solver=args.solver,
            )  # fmt: skip

        try:
            if study.sweep:  # every combination of the swept features a study of its own
                from .run.sweep import sweep, write_sweep

                def one(fixed, run=run):
                    result = run(fixed)
                    return result.summary, result.folder

                from .report.html import write_sweep_page

                record = sweep(study, one, log.info)
                write_sweep(args.out, record)
                missed += _say_sweep(record, args.out, write_sweep_page(args.out, record))
                continue
            missed += _say_answer(study, run(study))
        except Exception as error:  # one study's failure does not stop the others
            if len(studies) == 1:
                raise
            failed = max(failed, _say_error(error))
            continue
    if args.out.is_dir():
        write_index(args.out)
    return max(failed, 1 if (missed and args.strict) else EXIT_OK)


def _compare(args: argparse.Namespace) -> int:
    from .io.files import output_path
    from .report.compare import compare, format_rows, write_rows

    target = output_path(args.output, [args.run_a / "summary.json", args.run_b / "summary.json"])
    lines, rows = compare(args.run_a, args.run_b)
    write_rows(target, rows)  # first: a reader who stops reading loses nothing
    for line in [*lines, *format_rows(rows)]:
        print(line)
    print(f"{len(rows)} combinations -> {target}")
    return EXIT_OK


def _say_sweep(record: dict, out: Path, path: Path) -> int:
    """The one line of a sweep's answer; 1 without a recommendation."""
    from .mc.study import SWEPT

    chosen = record["chosen"]
    if not chosen:
        print(f"{record['study']}: no recommendation: {record['reason']} -> {path}")
        return 1
    best = chosen["recommended"]
    swept = ", ".join(f"{SWEPT[name][0]} IT{grade}" for name, grade in chosen["grades"].items())
    print(
        f"{record['study']}: IT{best['profile_grade']} profile, IT{best['bore_grade']} bores, {swept}, cost "
        f"{chosen['total_cost']:.2f} ({best['cost']:.2f} + {chosen['swept_cost']:.2f} swept), yield "
        f"{100 * best['yield']:.1f} % (lower bound {100 * best['yield_ci_low']:.1f} %), {len(record['visits'])} of "
        f"{record['combinations']} combinations run -> {out / chosen['run'] / 'report.html'}; the sweep: {path}"
    )
    return 0


def _say_answer(study, result) -> int:
    """The one line of a study's answer (and its cheapest open question); 1 without a
    recommendation."""
    chosen = result.summary.get("recommended")
    if chosen:
        print(
            f"{study.name}: IT{chosen['profile_grade']} profile, IT{chosen['bore_grade']} bores, cost "
            f"{chosen['cost']:.2f}, yield {100 * chosen['yield']:.1f} % (lower bound "
            f"{100 * chosen['yield_ci_low']:.1f} %) -> {result.folder / 'report.html'}"
        )
        for c in result.summary.get("borderline", [])[:1]:  # the cheapest open question
            low, high = 100 * c["yield_ci_low"], 100 * c["yield_ci_high"]
            print(
                f"{study.name}: borderline: IT{c['profile_grade']}/IT{c['bore_grade']} (cost {c['cost']:.2f}, "
                f"yield {100 * c['yield']:.1f} %, interval {low:.1f}–{high:.1f} %) may also meet the target; "
                + (f"about {c['samples_to_decide']:,}" if c.get("samples_to_decide") else "many more")
                + " samples per combination would decide"
            )
        return 0
    print(f"{study.name}: no recommendation: {result.summary.get('reason')} -> {result.folder / 'report.html'}")
    return 1


def _report(args: argparse.Namespace) -> int:
    from .report.html import write_index, write_report

    for folder in args.runs:
        if not folder.is_dir():
            from .report.html import ReportError

            raise ReportError(f"{folder}: no such run folder")
    for folder in args.runs:
        write_report(folder)
        print(f"{folder.name}: {folder / 'report.html'}, {folder / 'report.pdf'}")
    for out in {folder.resolve().parent for folder in args.runs}:
        write_index(out)
    return EXIT_OK


def _profile(args: argparse.Namespace) -> int:
    from .errors import InputError
    from .io.files import output_path
    from .io.profile import check_zones, write_profile
    from .io.study import load_study
    from .model.tolerances import ToleranceError, grade_name

    if not 0.001 <= args.chord_um <= 100.0:
        raise InputError(f"--chord-um: between 0.001 and 100 µm (a chord tolerance for cutting), got {args.chord_um:g}")
    study = load_study(args.study)
    if args.bore_grade is not None and study.drive.output is None:
        raise InputError(f"--bore-grade: {args.study} has no output mechanism, so no bores to draw")
    given = args.output or Path(f"{study.name}-IT{args.grade}.dxf")
    if given.suffix.lower() != ".dxf":
        raise InputError(f"-o {given}: give a .dxf file (the SVG is written beside it, {given.stem}.svg)")
    target = output_path(given, [args.study])
    output_path(target.with_suffix(".svg"), [args.study])  # refused before anything is written
    # The bores at --bore-grade, or at the study's one bore grade (a fixed class: "H7"), or at --grade.
    bore_grade = args.bore_grade
    if bore_grade is None:
        bore_grade = study.bore_grades[0] if len(study.bore_grades) == 1 else args.grade
    check_zones(study.drive, study.profile_modification, args.grade, bore_grade, study.profile_centred)
    try:
        bore_offset = study.bore_offset(int(grade_name(bore_grade)[2:])) if study.drive.output is not None else 0.0
    except (ToleranceError, ValueError) as error:
        raise InputError(f"--bore-grade: {study.bore_fit}{bore_grade}: {error}") from None
    info = write_profile(
        study.drive, study.profile_modification, args.grade, bore_grade, target, args.chord_um / 1000.0,
        study.title, centred=study.profile_centred, bore_offset=bore_offset,
    )  # fmt: skip
    bores = ""
    if info["bore_zone_mm"] is not None:
        start = f" from +{bore_offset * 1000:.4g} µm" if bore_offset else ""
        bores = f"; bores +{info['bore_zone_mm'] * 1000:.4g} µm radial{start}"
    where = "wide, centred on the profile" if study.profile_centred else "further in"
    print(
        f"{study.name}: {info['dxf']} and {info['svg']}: profile {info['profile_points']:,} points within "
        f"{args.chord_um:g} µm of the curve, IT{args.grade} zone {info['profile_zone_mm'] * 1000:.4g} µm "
        f"{where}{bores}"
    )
    return EXIT_OK


def _allowable(args: argparse.Namespace) -> int:
    from .analysis.allowable import allowable_bore, allowable_for_yield, allowable_profile
    from .errors import AnalysisError
    from .io.study import load_study
    from .model.tolerances import profile_zone

    study = load_study(args.study)
    if study.sweep:
        names = ", ".join(f"tolerances.{name}_grades" for name, _ in study.sweep)
        raise AnalysisError(
            f"{args.study}: sweeps {names}: an allowable tolerance needs one grade of each; give a copy with one grade"
        )
    drive = study.drive
    play = [x for x in (args.lost_motion_arcmin, args.dphi_rad) if x is not None]
    if len(play) > 1:
        raise AnalysisError("give --lost-motion-arcmin or --dphi-rad, not both")
    if not play and args.fluctuation_percent is None:
        raise AnalysisError("give a limit: --lost-motion-arcmin, --dphi-rad or --fluctuation-percent")
    if play and args.profile_grade is None and args.profile_error_mm is None:
        raise AnalysisError("a bore tolerance needs the profile: --profile-grade or --profile-error-mm")
    if args.for_yield and args.dphi_rad is not None:
        raise AnalysisError("--yield works with --lost-motion-arcmin, the figure a run accepts against, not --dphi-rad")
    if args.for_yield and play and args.profile_grade is None:
        raise AnalysisError("--yield needs --profile-grade: the zone its per-tooth errors are drawn in")
    um = 1000.0
    titled = []

    def title() -> None:  # once, before the first answer: a refusal prints only its own line
        if not titled:
            print(f"{study.name}: {study.title}")
            titled.append(True)

    if play:
        if args.profile_grade is not None:
            g = args.profile_grade
            d = study.profile_floor(g) + profile_zone(drive, g) + study.ring_pin_range[1]
            named = f"IT{args.profile_grade}, {d * um:.4g} µm"
        else:
            d = args.profile_error_mm
            named = f"{d * um:.4g} µm"
        answer = allowable_bore(drive, d, lost_motion_arcmin=args.lost_motion_arcmin, dphi_rad=args.dphi_rad)
        title()
        fit = answer.details["fit"]
        figure = "lost motion" if answer.details["figure"] == "lost_motion_arcmin" else "Δφ"
        unit = "arcmin" if figure == "lost motion" else "rad"
        limit = answer.details["limit"]
        print(f"allowable bore clearance for {figure} ≤ {limit:g} {unit}, profile {named} on every tooth")
        terms = ", ".join(
            f"{k} = {v['value']:.5g} [{v['ci_low']:.4g}, {v['ci_high']:.4g}]" for k, v in fit["coefficients"].items()
        )
        print(f"  fitted surface {fit['formula']}: {terms}; R² {fit['rsquared']:.6f} ({fit['rsquared_kind']})")
        if answer.estimate_mm is not None:
            print(f"  estimate from the surface: {answer.estimate_mm * um:.4g} µm radial clearance")
        print(
            f"  exact solver, every bore at the limit: {answer.allowable_mm * um:.4g} µm radial clearance "
            f"(a bore diameter tolerance of {2 * answer.allowable_mm * um:.4g} µm)"
        )
        _print_grade(answer, unit)
        if args.for_yield:
            limited = study.replace(limits=_limits(study, lost_motion=args.lost_motion_arcmin))
            result = allowable_for_yield(
                limited, "bore", profile_grade=args.profile_grade, samples=args.samples, progress=_progress
            )
            _print_yield(result)
    if args.fluctuation_percent is not None:
        answer = allowable_profile(drive, args.fluctuation_percent)
        title()
        print(f"allowable profile error for fluctuation ≤ {args.fluctuation_percent:g} %")
        print(f"  exact solver, the same error on every tooth: {answer.allowable_mm * um:.4g} µm")
        _print_grade(answer, "%")
        if args.for_yield:
            limited = study.replace(limits=_limits(study, fluctuation=args.fluctuation_percent))
            result = allowable_for_yield(
                limited, "profile", bore_grade=args.bore_grade, samples=args.samples, progress=_progress
            )
            _print_yield(result)
    return EXIT_OK


def _progress(line: str) -> None:
    """A progress line of a long computation, on standard error (the answer goes to standard output)."""
    print(f"  {line}", file=sys.stderr, flush=True)


def _limits(study, *, fluctuation: float | None = None, lost_motion: float | None = None):
    from dataclasses import replace

    changes = {"fluctuation_percent": fluctuation} if fluctuation is not None else {}
    if lost_motion is not None:
        changes["lost_motion_arcmin"] = lost_motion
    return replace(study.limits, **changes)


def _print_grade(answer, unit: str) -> None:
    if answer.grade is None:
        print("  no IT grade is fine enough")
        return
    zone = answer.grade_zone_mm * 1000
    line = f"  coarsest grade: IT{answer.grade} (zone {zone:.4g} µm: {answer.grade_value:.4g} {unit})"
    if answer.coarser_value is not None:
        line += f"; IT{answer.grade + 1} gives {answer.coarser_value:.4g} {unit}"
    print(line)


def _print_yield(answer) -> None:
    print(f"for a yield: {answer.criterion}")
    print(f"  {answer.method}: allowable zone {answer.allowable_mm * 1000:.4g} µm")
    if answer.grade is None:
        print("  no IT grade is fine enough")
    else:
        line = f"  coarsest grade: IT{answer.grade} (lower bound {answer.grade_value:.1%})"
        if answer.coarser_value is not None:
            line += f"; IT{answer.grade + 1}: {answer.coarser_value:.1%}"
        print(line)
        samples = answer.details.get("samples")
        target = answer.details.get("target_yield")
        if answer.coarser_value is not None and target is not None and answer.coarser_value >= target - 0.05:
            print(
                f"  IT{answer.grade + 1} misses the target narrowly on these {samples or 'few'} samples: near the "
                "target the answer depends on the samples drawn; a run of the study decides it with its own interval "
                "(its report), or give --samples more here"
            )
    check = answer.details.get("exact_check")
    if check:
        gaps = ", ".join(f"{k} {v:.2g}" for k, v in check["largest_relative_difference"].items())
        print(f"  fast path against the exact solver on {check['samples']} samples: largest relative difference {gaps}")


def _bench(args: argparse.Namespace) -> int:
    from .bench import bench_monte_carlo, bench_paper_cells

    result = bench_paper_cells(max(1, args.repeats))
    print(
        f"paper cells: {result['cells']} in one 'montecarlo evaluate' call: "
        f"wall {result['wall_best_s']:.2f} s best, {result['wall_median_s']:.2f} s median "
        f"(start-up included; target < 3 s); solve alone {result['solve_s']:.2f} s"
    )
    mc = bench_monte_carlo()
    print(
        f"Monte Carlo, Table 1 drive, IT7/IT7, per-tooth and per-bore errors, all metrics: fast path "
        f"{mc['fast_samples_per_s']:,.0f} samples/s on {mc['threads']} threads ({mc['thread_samples_per_s']:,.0f} "
        f"in one) over {mc['samples']:,} samples (target 20,000), {mc['fallback_share']:.2%} handed to the exact "
        f"solver; exact solver {mc['exact_samples_per_s']:.1f} samples/s on {mc['threads']} threads (target 30), "
        f"speed-up {mc['speed_up']:,.0f}x, "
        f"largest difference on {mc['exact_samples']} samples: fluctuation {mc['worst_fluctuation_difference']:.1e}, "
        f"lost motion {mc['worst_lost_motion_difference']:.1e} (relative); tables {mc['table_build_s']:.1f} s, "
        f"kernels ready in {mc['warm_up_s']:.1f} s"
    )
    print(
        f"one engine chunk of {mc['run_samples']:,} samples (sampling included): "
        f"{mc['run_samples_per_s']:,.0f} samples/s"
    )
    from .bench import bench_tip_events

    for row in bench_tip_events():
        pg, bg = row["grades"]
        print(
            f"tip events, IT{pg}/IT{bg}: {row['tip_events']} of {row['samples']:,} fully per-tooth samples "
            f"(fluctuation ≥ 50 %; {row['exact_tip_events']} by the exact solver too); {row['disagreements']} "
            f"disagree beyond the audit's tolerance; largest relative difference lost motion "
            f"{row['largest_lost_motion_arcmin']:.1e}, TE {row['largest_te_pp_arcsec']:.1e}, φ0 "
            f"{row['largest_phi0_rad']:.1e}, Δφ {row['largest_dphi_rad']:.1e}"
        )

    from .bench import bench_places

    places = bench_places()
    differences = ", ".join(f"{name} {value:.1e}" for name, value in places["largest_difference"].items())
    print(
        f"parts off their places (docs/model.md §6.7), Table 1 drive IT7/IT7, every place toleranced: fast path "
        f"{places['fast_samples_per_s']:,.0f} samples/s on {places['threads']} threads "
        f"({places['thread_samples_per_s']:,.0f} in one), a whole engine chunk {places['chunk_samples_per_s']:,.0f} "
        f"samples/s, {places['handed_over']} of {places['samples']:,} handed to the exact solver; exact solver "
        f"{places['exact_samples_per_s']:.1f} samples/s, largest relative difference on {places['exact_samples']} "
        f"samples: {differences}"
    )
    differences = ", ".join(f"{name} {value:.1e}" for name, value in places["loaded_difference"].items())
    print(
        f"  and under load (500 N·m on 10 mm): loaded fast path {places['loaded_samples_per_s']:,.0f} samples/s on "
        f"{places['threads']} threads, {places['loaded_handed_over']} of {places['samples']:,} handed to the "
        f"reference; largest relative difference from the reference on {places['exact_samples']} samples: "
        f"{differences}"
    )
    from .bench import bench_loaded

    loaded = bench_loaded()
    differences = ", ".join(f"{name} {value:.1e}" for name, value in loaded["largest_difference"].items())
    print(
        f"loaded drive (docs/model.md §8), Table 1 drive IT7/IT7, 500 N·m on 10 mm: loaded fast path "
        f"{loaded['fast_samples_per_s']:,.0f} samples/s on {loaded['threads']} threads "
        f"({loaded['thread_samples_per_s']:,.0f} in one) over {loaded['samples']:,} samples, "
        f"{loaded['handed_over']} handed to the reference; a whole engine chunk with every rigid and loaded "
        f"figure {loaded['chunk_samples_per_s']:,.0f} samples/s (target 5,000); every figure finite: "
        f"{'yes' if loaded['finite'] else 'NO'}; reference {loaded['reference_samples_per_s']:.1f} samples/s on one "
        f"thread, largest relative difference on {loaded['reference_samples']} samples: {differences}; "
        f"tables {loaded['table_build_s']:.2f} s"
    )

    def say(line: str) -> None:
        print(f"  {line}", file=sys.stderr)

    if args.runs:
        from .bench import bench_million, bench_run_throughput, format_million, format_run_throughput

        print(format_run_throughput(bench_run_throughput(say=say)))
        print(format_million(bench_million(say=say)))
    if args.quick_start:
        from .bench import bench_quickstart, format_quickstart

        print(format_quickstart(bench_quickstart(say=say)))
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    args = _parser().parse_args(argv)
    handlers = {
        "evaluate": _evaluate,
        "reproduce": _reproduce,
        "run": _run,
        "report": _report,
        "compare": _compare,
        "allowable": _allowable,
        "profile": _profile,
        "bench": _bench,
    }
    try:
        return handlers[args.command](args)
    except KeyboardInterrupt:
        print("montecarlo: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader stopped reading (| head): not an error of ours
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except Exception as error:
        return _say_error(error)


def _cut(message: str, longest: int = 240, line: int = 4000) -> str:
    """``message`` with every word longer than ``longest`` characters, and then the whole if
    longer than ``line``, cut in the middle: a bad input's value is quoted in its line, and a
    100,000-character cell should not be (a path keeps its start and its file's name)."""

    def middle(text: str, size: int) -> str:
        return text if len(text) <= size else f"{text[: size // 2]}…[{len(text):,} characters]…{text[-size // 4 :]}"

    return middle(" ".join(middle(word, longest) for word in message.split(" ")), line)


def _say_error(error: Exception) -> int:
    """One line on standard error for ``error``; its exit code.

    Bad input (2, :class:`InputError`) and what the machine refuses (2: a path that cannot
    be written, a full disk, each named); the fast path disagreeing systematically (3,
    with what to do); anything else is a bug or a solver failure (3, said so).
    """
    from .errors import AuditStopped, InputError

    if isinstance(error, InputError):
        print(f"montecarlo: {_cut(str(error))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if isinstance(error, OSError) and error.strerror:
        where = f"{error.filename}: " if error.filename else ""
        print(f"montecarlo: {where}{error.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if isinstance(error, AuditStopped):
        print(f"montecarlo: {error}", file=sys.stderr)
        return EXIT_INTERNAL
    print(f"montecarlo: internal error: {type(error).__name__}: {error}", file=sys.stderr)
    return EXIT_INTERNAL
