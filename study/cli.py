"""Command line: ``python -m study <command>``.

Commands
--------
bench
    Timing benchmarks in one process with ``OPENBLAS_NUM_THREADS=1``; prints a table of
    median / p90 / p99 / max [µs] and, with ``--out DIR``, writes ``DIR/bench.json``.

User errors (bad options, unwritable paths, invalid values) print one line to stderr and
exit with code 2; there is no traceback.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

from study.timing import pin_blas_threads

__all__ = ["main"]


def _bench(args: argparse.Namespace) -> int:
    from study.bench_plants import bench_plants

    results = bench_plants(repeats=args.repeats, stance_runs=args.stance_runs)
    width = max(len(d.name) for d in results)
    print(
        f"{'benchmark':<{width}}  {'n':>6}  {'median':>9}  {'p90':>9}  {'p99':>9}  {'max':>9}  [µs]"
    )
    for d in results:
        print(
            f"{d.name:<{width}}  {d.samples:>6}  {d.median_us:>9.1f}  {d.p90_us:>9.1f}  "
            f"{d.p99_us:>9.1f}  {d.max_us:>9.1f}"
        )
    if args.out is not None:
        out = Path(args.out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            payload = {
                "python": platform.python_version(),
                "machine": platform.machine(),
                "processor": platform.processor(),
                "results": [d.as_dict() for d in results],
            }
            (out / "bench.json").write_text(json.dumps(payload, indent=2))
        except OSError as err:
            print(f"error: --out {out}: {err.strerror}", file=sys.stderr)
            return 2
        print(f"wrote {out / 'bench.json'}")
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is out of range; allowed: >= 1")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m study", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    bench = sub.add_parser("bench", help="timing benchmarks (OPENBLAS_NUM_THREADS=1)")
    bench.add_argument("--out", help="write DIR/bench.json")
    bench.add_argument(
        "--repeats",
        type=_positive_int,
        default=20000,
        help="calls per micro-benchmark (default 20000)",
    )
    bench.add_argument(
        "--stance-runs", type=_positive_int, default=30, help="simulated stances (default 30)"
    )
    bench.set_defaults(func=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code (2 for user errors)."""
    pin_blas_threads()
    parser = build_parser()
    args = parser.parse_args(argv)  # argparse exits with code 2 on bad options
    return int(args.func(args))
