"""Command line: ``python -m study <command>``.

Commands
--------
compare
    Run the study (every scenario x applicable backend x solver x variant), write the
    results, figures, ``report.html`` and ``report.pdf`` to ``--out`` (default
    ``./study-output``).
list
    Scenarios, backends and solvers, and whether each is available (and why not).
report DIR
    Re-render the report from stored results, without simulating (a sweep directory gets
    the sweep report).
sweep --config FILE.toml
    A robustness sweep (``study.sweep``): resumable SQLite store, local process pool or Dask.
bench
    Timing benchmarks in one process (``OPENBLAS_NUM_THREADS=1``), interleaved; prints a
    table of median / p90 / p99 / max [us] and, with ``--out DIR``, writes ``DIR/bench.json``.

User errors (unknown names, bad config keys or values, malformed TOML, unwritable paths)
print one line ``error: ...`` to stderr and exit with code 2; there is no traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from study.errors import UsageError
from study.timing import pin_blas_threads

__all__ = ["main"]


def _writable_dir(path: str) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise UsageError(f"--out {out}: cannot write there ({err.strerror})") from None
    return out


def _progress(total_label: str):
    """A tqdm progress callback on a terminal (quiet when not a tty or under CI)."""
    if not sys.stderr.isatty() or os.environ.get("CI"):
        return None, lambda: None
    try:
        from tqdm import tqdm
    except ImportError:
        return None, lambda: None
    bar = None

    def update(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=total_label, unit="trial", file=sys.stderr)
        bar.update(done - bar.n)

    return update, lambda: bar.close() if bar is not None else None


def _quick(config):
    """Short defaults for smoke tests: one variant per scenario, daqp only."""
    from dataclasses import replace

    s = replace(
        config.study,
        traction_qp_solvers=("daqp",),
        mpc_solvers=("daqp",),
        monoped_variants=("improved", "paper"),
        biped_cases=("unlevel",),
    )
    return replace(config, study=s)


def _compare(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from reports import render_report
    from study.config import load_config
    from study.runner import run_study

    overrides = list(args.set or [])
    config = load_config(args.config, overrides)
    if args.quick:
        config = _quick(config)
    s = config.study
    if args.scenario:
        s = replace(s, scenarios=tuple(args.scenario))
    if args.backend:
        s = replace(s, backends=tuple(args.backend))
    if args.solver:
        s = replace(s, traction_qp_solvers=tuple(args.solver), mpc_solvers=tuple(args.solver))
    if args.seed is not None:
        s = replace(s, seed=args.seed)
    config = replace(config, study=s)
    out = _writable_dir(args.out)
    update, close = _progress("compare")
    start = time.perf_counter()
    rows = run_study(config, out, jobs=args.jobs, progress=update, argv=sys.argv)
    close()
    render_report(out, pdf=not args.no_pdf)
    ok = sum(r["status"] == "ok" for r in rows)
    met = sum(bool(r["success"]) for r in rows if r["status"] == "ok")
    print(
        f"{len(rows)} trials ({ok} run, {len(rows) - ok} skipped or failed), "
        f"{met} met the task, in {time.perf_counter() - start:.1f} s"
    )
    print(
        f"wrote {out / 'summary.csv'}, {out / 'report.html'}"
        + ("" if args.no_pdf else f", {out / 'report.pdf'}")
    )
    return 0


def _list(args: argparse.Namespace) -> int:
    import importlib.util

    from controllers import available_backends
    from controllers.solvers import available_solvers
    from study.config import MONOPED_VARIANTS, SCENARIOS

    print("scenarios:", ", ".join(SCENARIOS))
    print("monoped_leap variants:", ", ".join(MONOPED_VARIANTS))
    print("backends:")
    for name, info in available_backends().items():
        state = "available" if info.available else f"unavailable ({info.reason})"
        print(f"  {name:22s} {state:12s} {info.summary}")
    print("solvers:")
    for name, solver in available_solvers().items():
        print(
            f"  {name:22s} "
            + ("available" if solver.available else f"unavailable ({solver.reason})")
        )
    have = importlib.util.find_spec("cvxpy") is not None
    print(
        f"  {'cvxpy':22s} "
        + (
            "available (mpc reference only)"
            if have
            else "unavailable (pip install 'anchoring-study[mpc]')"
        )
    )
    return 0


def _report(args: argparse.Namespace) -> int:
    from reports import ReportError, render_report

    try:
        out = render_report(args.directory, pdf=not args.no_pdf)
    except ReportError as err:
        raise UsageError(str(err)) from None
    print("wrote " + ", ".join(str(p) for p in out.values()))
    return 0


def _bench(args: argparse.Namespace) -> int:
    from study.bench import print_table, run_benchmarks

    results = run_benchmarks(repeats=args.repeats, quick=args.quick)
    print_table(results)
    if args.out is not None:
        out = _writable_dir(args.out)
        (out / "bench.json").write_text(json.dumps(results, indent=1))
        print(f"wrote {out / 'bench.json'}")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from study.sweep import load_sweep, run_sweep

    spec = load_sweep(args.config)
    factory = _executor_factory(args)
    out = _writable_dir(args.out)
    bar = None
    if sys.stderr.isatty() and not os.environ.get("CI"):
        try:
            from tqdm import tqdm
        except ImportError:
            tqdm = None
        if tqdm is not None:
            bar = tqdm(desc="sweep", unit="trial", file=sys.stderr)

    def progress(done: int, total: int, failures: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)
            bar.set_postfix(failures=failures)

    from concurrent.futures.process import BrokenProcessPool

    try:
        outcome = run_sweep(spec, out, factory, progress)
    except BrokenProcessPool as err:
        print(
            f"error: a worker process died ({err}); every finished trial is stored in "
            f"{out / 'results.sqlite'}: run the same command again to resume",
            file=sys.stderr,
        )
        return 1
    finally:
        if bar is not None:
            bar.close()
    print(
        f"{outcome.total} trials: {outcome.skipped} already stored, {outcome.computed} "
        f"computed in {outcome.seconds:.1f} s, {outcome.errors} with status error; "
        f"results in {out / 'results.sqlite'}"
    )
    return 0


def _executor_factory(args: argparse.Namespace):
    """A concurrent.futures executor factory: process pool, local Dask or a Dask scheduler."""
    if args.scheduler or args.dask:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise UsageError(
                "Dask needs distributed: pip install 'anchoring-study[dask]'"
            ) from None
        if args.scheduler:
            try:
                client = Client(args.scheduler, timeout=args.timeout)
            except (OSError, TimeoutError) as err:
                raise UsageError(
                    f"--scheduler {args.scheduler}: no answer within {args.timeout:g} s ({err})"
                ) from None
        else:
            cluster = LocalCluster(
                n_workers=args.jobs, threads_per_worker=1, processes=True, dashboard_address=None
            )
            client = Client(cluster)

        def factory():
            return _DaskExecutor(client)

        return factory
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        return lambda: ProcessPoolExecutor(max_workers=args.jobs)
    return None


class _DaskExecutor:
    """A Dask client's concurrent.futures executor that also closes the client."""

    def __init__(self, client) -> None:
        self.client = client
        self.executor = client.get_executor(pure=False)

    def submit(self, fn, *args):
        return self.executor.submit(fn, *args)

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        self.executor.shutdown(wait=wait)
        cluster = getattr(self.client, "cluster", None)
        self.client.close()
        if cluster is not None:
            cluster.close()


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is out of range; allowed: >= 1")
    return value


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit code 2, no usage dump)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"error: {self.prog}: {message}\n")


def _choice(kind: str, allowed: tuple[str, ...]):
    """An argparse type accepting one of ``allowed``, suggesting a close match otherwise."""
    import difflib

    def parse(text: str) -> str:
        if text in allowed:
            return text
        close = difflib.get_close_matches(text, list(allowed), n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise argparse.ArgumentTypeError(
            f"unknown {kind} {text!r}{hint} (allowed: {', '.join(allowed)})"
        )

    return parse


def build_parser() -> argparse.ArgumentParser:
    from study.config import SCENARIOS, registered_backends

    backends = registered_backends()

    parser = _Parser(prog="python -m study", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    cmp_ = sub.add_parser("compare", help="run the study and write results + report")
    solvers = ("daqp", "osqp", "clarabel", "cvxpy")
    cmp_.add_argument(
        "--scenario",
        action="append",
        type=_choice("scenario", SCENARIOS),
        help=f"run only this scenario (repeatable): {', '.join(SCENARIOS)}",
    )
    cmp_.add_argument(
        "--backend",
        action="append",
        type=_choice("backend", backends),
        help=f"run only this backend (repeatable): {', '.join(backends)}",
    )
    cmp_.add_argument(
        "--solver",
        action="append",
        type=_choice("solver", solvers),
        help=f"QP solver for traction_qp and mpc (repeatable): {', '.join(solvers)}",
    )
    cmp_.add_argument("--out", default="study-output", help="output directory")
    cmp_.add_argument("--config", help="TOML file with config sections")
    cmp_.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config key, e.g. monoped_leap.phi_target=-0.8",
    )
    cmp_.add_argument("--seed", type=int, help="seed recorded with the results")
    cmp_.add_argument("--quick", action="store_true", help="short study for smoke tests")
    cmp_.add_argument("--no-pdf", action="store_true", help="skip report.pdf")
    cmp_.add_argument(
        "--jobs",
        type=_positive_int,
        default=min(2, os.cpu_count() or 1),
        help="parallel worker processes (default: 2 on this 2-core class)",
    )
    cmp_.set_defaults(func=_compare)

    lst = sub.add_parser("list", help="scenarios, backends, solvers and their availability")
    lst.set_defaults(func=_list)

    rep = sub.add_parser("report", help="re-render the report of an output directory")
    rep.add_argument("directory")
    rep.add_argument("--no-pdf", action="store_true", help="skip report.pdf")
    rep.set_defaults(func=_report)

    sw = sub.add_parser("sweep", help="robustness sweep (resumable; local pool or Dask)")
    sw.add_argument("--config", required=True, help="sweep TOML file (see sweeps/example.toml)")
    sw.add_argument("--out", default="sweep-output", help="output directory")
    sw.add_argument(
        "--jobs",
        type=_positive_int,
        default=min(2, os.cpu_count() or 1),
        help="worker processes (local pool or local Dask cluster)",
    )
    sw.add_argument("--dask", choices=("local",), help="run on a local Dask cluster")
    sw.add_argument("--scheduler", help="address of an existing Dask scheduler, tcp://host:port")
    sw.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        help="seconds to wait for the Dask scheduler (default 10)",
    )
    sw.set_defaults(func=_sweep)

    bench = sub.add_parser("bench", help="timing benchmarks (OPENBLAS_NUM_THREADS=1)")
    bench.add_argument("--out", help="write DIR/bench.json")
    bench.add_argument(
        "--repeats",
        type=_positive_int,
        default=2000,
        help="samples per micro-benchmark (default 2000)",
    )
    bench.add_argument("--quick", action="store_true", help="fewer samples (smoke test)")
    bench.set_defaults(func=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code (2 for user errors)."""
    pin_blas_threads()
    parser = build_parser()
    args = parser.parse_args(argv)  # argparse itself exits with code 2 on bad options
    from common.errors import StudyError

    try:
        return int(args.func(args))
    except StudyError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
