"""Command line: ``montecarlo evaluate | reproduce | bench``.

Exit codes: 0 done, 2 bad input (one line on stderr, nothing written), 3 internal error.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from . import __version__

EXIT_OK, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, as for every bad input
        self.exit(EXIT_BAD_INPUT, f"montecarlo: {message} (see 'montecarlo {self.prog.split()[-1]} --help')\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 4:
        raise argparse.ArgumentTypeError(f"must be at least 4, got {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="montecarlo", description="Tolerance grades for cycloidal drives.")
    parser.add_argument("--version", action="version", version=f"montecarlo {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    evaluate = commands.add_parser("evaluate", help="solve a CSV of drives, one row per case")
    evaluate.add_argument("cases", type=Path, help="input CSV (columns: see README)")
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

    bench = commands.add_parser("bench", help="measure the solver's speed")
    bench.add_argument("--repeats", type=int, default=3, help="runs of the timed command (default 3)")
    return parser


def _evaluate(args: argparse.Namespace) -> int:
    from .cases import evaluate_file

    count = evaluate_file(args.cases, args.output, args.angles_per_pitch)
    print(f"{count} cases solved -> {args.output}", file=sys.stderr)
    return EXIT_OK


def _reproduce(args: argparse.Namespace) -> int:
    from .cases import write_atomically
    from .reproduce import COLUMNS, cell_row, format_table, reproduce

    cells = reproduce(args.angles_per_pitch)
    print(format_table(cells))
    write_atomically(args.output, COLUMNS, (cell_row(c) for c in cells))
    print(f"{len(cells)} cells -> {args.output}", file=sys.stderr)
    return EXIT_OK


def _bench(args: argparse.Namespace) -> int:
    from .bench import bench_paper_cells

    result = bench_paper_cells(max(1, args.repeats))
    print(
        f"paper cells: {result['cells']} in one 'montecarlo evaluate' call: "
        f"wall {result['wall_best_s']:.2f} s best, {result['wall_median_s']:.2f} s median "
        f"(start-up included; target < 3 s); solve alone {result['solve_s']:.2f} s"
    )
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    from .cases import CaseError
    from .geometry import GeometryError
    from .tolerances import ToleranceError

    args = _parser().parse_args(argv)
    handlers = {"evaluate": _evaluate, "reproduce": _reproduce, "bench": _bench}
    try:
        return handlers[args.command](args)
    except (CaseError, GeometryError, ToleranceError) as error:
        print(f"montecarlo: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("montecarlo: interrupted", file=sys.stderr)
        return 130
    except Exception as error:  # a bug or a solver failure: say so, keep it short
        print(f"montecarlo: internal error: {type(error).__name__}: {error}", file=sys.stderr)
        return EXIT_INTERNAL
