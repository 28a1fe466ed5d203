"""Command line: ``python -m study <command>``.

Commands
--------
compare
    Run the study (every scenario x applicable backend x solver x variant), write the
    results, figures, ``report.html`` and ``report.pdf`` to ``--out`` (default
    ``./study-output``).
list
    Scenarios and their variants, backends and their solvers, and whether each is available
    (and why not).
report DIR
    Re-render the report from stored results, without simulating (a sweep directory gets
    the sweep report).
sweep --config FILE.toml
    A robustness sweep (``study.sweep``): resumable SQLite store, local process pool or Dask.
bench
    Timing benchmarks in one process (``OPENBLAS_NUM_THREADS=1``), interleaved; prints a
    table of median / p90 / p99 / max [us] and, with ``--out DIR``, writes ``DIR/bench.json``.
diff DIR_A DIR_B [--tol T]
    The config keys and the non-timing summary values that differ between two ``compare``
    outputs (:mod:`study.diff`); exit code 0 when equal, 1 when not.

The choices of ``--scenario``, ``--backend`` and ``--solver`` come from the registries
(:data:`study.scenarios.SCENARIOS`, :func:`controllers.available_backends` and each
backend's ``solvers``). User errors (unknown names, bad config keys or values, malformed
TOML, unwritable paths) print one line ``error: ...`` to stderr and exit with code 2, before
any work; there is no traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from common.errors import StudyError
from common.suggest import unknown_choice
from study.errors import UsageError

if TYPE_CHECKING:
    from study.config import StudyConfig

__all__ = ["build_parser", "main"]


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


def _bar(desc: str) -> Any:
    """A tqdm progress bar on a terminal; None when not a tty, under CI or without tqdm."""
    if not sys.stderr.isatty() or os.environ.get("CI"):
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(desc=desc, unit="trial", file=sys.stderr)


def _solvers() -> dict[str, tuple[str, ...]]:
    """The accepted solvers of every available backend that has any."""
    from controllers import available_backends
    from controllers.registry import backend_class

    return {
        name: backend_class(name).solvers
        for name, info in available_backends().items()
        if info.available and backend_class(name).solvers
    }


def _quick(config: StudyConfig) -> StudyConfig:
    """Short defaults for smoke tests: the first solver of every backend and the first two
    variants of every scenario."""
    from study.scenarios import SCENARIOS

    for name, section in config.sections.items():
        if section.select_key:
            keep = 2 if name in SCENARIOS else 1
            config = config.replace(name, **{section.select_key: section.selected[:keep]})
    return config


def _with_solvers(config: StudyConfig, requested: Iterable[str]) -> StudyConfig:
    """``--solver``: every selected backend that accepts a requested solver runs those it
    accepts (the others keep their ``solvers``); a solver that no selected backend accepts is
    an error naming the backends that do."""
    accepted = _solvers()
    requested = tuple(requested)
    selected = [b for b in config.study.backends if b in accepted]
    for solver in requested:
        if not any(solver in accepted[b] for b in selected):
            takers = [b for b, s in accepted.items() if solver in s]
            where = ", ".join(takers) if takers else "no backend"
            chosen = ", ".join(config.study.backends)
            raise UsageError(
                f"--solver {solver}: no selected backend ({chosen}) accepts it; "
                f"accepted by: {where}"
            )
    for backend in selected:
        mine = tuple(s for s in requested if s in accepted[backend])
        if mine:
            config = config.replace(backend, solvers=mine)
    return config


def _compare_config(args: argparse.Namespace) -> StudyConfig:
    """The config of ``compare``: file, ``--set``, ``--quick`` and the selection options."""
    from study.config import load_config

    config = load_config(args.config, list(args.set or []))
    if args.quick:
        config = _quick(config)
    if args.scenario:
        config = config.replace("study", scenarios=tuple(args.scenario))
    if args.backend:
        config = config.replace("study", backends=tuple(args.backend))
    if args.seed is not None:
        config = config.replace("study", seed=args.seed)
    if args.solver:
        config = _with_solvers(config, args.solver)
    return config


def _compare(args: argparse.Namespace) -> int:
    from reports import render_report
    from study.runner import run_study

    config = _compare_config(args)
    out = _writable_dir(args.out)
    bar = _bar("compare")

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    start = time.perf_counter()
    try:
        rows = run_study(config, out, jobs=args.jobs, progress=progress, argv=sys.argv)
    finally:
        if bar is not None:
            bar.close()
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
    from controllers import available_backends
    from controllers.solvers import available_solvers
    from study.scenarios import SCENARIOS

    print("scenarios:")
    for name, spec in SCENARIOS.items():
        print(f"  {name:22s} {spec.template_class:4s} {spec.summary}")
        for v in spec.variants:
            if v.name:
                print(f"    {v.name:20s} {v.summary}")
    accepted = _solvers()
    print("backends:")
    for name, info in available_backends().items():
        state = "available" if info.available else f"unavailable ({info.reason})"
        print(f"  {name:22s} {state:12s} {info.summary}")
        if name in accepted:
            print(f"    solvers: {', '.join(accepted[name])}")
    print("solvers:")
    registered = available_solvers()
    for name in dict.fromkeys([*registered, *(s for names in accepted.values() for s in names)]):
        takers = ", ".join(b for b, names in accepted.items() if name in names) or "no backend"
        entry = registered.get(name)
        if entry is None:
            print(f"  {name:22s} {'':12s} the backend's own (accepted by {takers})")
            continue
        state = "available" if entry.available else f"unavailable ({entry.reason})"
        print(f"  {name:22s} {state:12s} {entry.summary} (accepted by {takers})")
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

    out = _writable_dir(args.out) if args.out is not None else None
    results = run_benchmarks(repeats=args.repeats, quick=args.quick)
    print_table(results)
    if out is not None:
        (out / "bench.json").write_text(json.dumps(results, indent=1))
        print(f"wrote {out / 'bench.json'}")
    return 0


def _diff(args: argparse.Namespace) -> int:
    from study.diff import diff_outputs

    result = diff_outputs(args.a, args.b, tol=args.tol, config=not args.no_config)
    print(result.table())
    return 0 if result.equal else 1


def _sweep(args: argparse.Namespace) -> int:
    from concurrent.futures.process import BrokenProcessPool

    from study.sweep import load_sweep, run_sweep

    spec = load_sweep(args.config)
    factory = _executor_factory(args)
    out = _writable_dir(args.out)
    bar = _bar("sweep")

    def progress(done: int, total: int, failures: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)
            bar.set_postfix(failures=failures)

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


def _executor_factory(args: argparse.Namespace) -> Callable[[], Any] | None:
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

        def factory() -> _DaskExecutor:
            return _DaskExecutor(client)

        return factory
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        return lambda: ProcessPoolExecutor(max_workers=args.jobs)
    return None


class _DaskExecutor:
    """A Dask client's concurrent.futures executor that also closes the client."""

    def __init__(self, client: Any) -> None:
        self.client = client
        self.executor = client.get_executor(pure=False)

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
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


def _nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"{value:g} is out of range; allowed: >= 0")
    return value


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit code 2, no usage dump)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"error: {self.prog}: {message}\n")


def _choice(kind: str, allowed: Iterable[str]) -> Callable[[str], str]:
    """An argparse type accepting one of ``allowed``, suggesting a close match otherwise."""
    choices = tuple(allowed)

    def parse(text: str) -> str:
        if text in choices:
            return text
        raise argparse.ArgumentTypeError(unknown_choice(kind, text, choices))

    return parse


def _add_jobs(parser: argparse.ArgumentParser, jobs: int, text: str) -> None:
    parser.add_argument(
        "--jobs", type=_positive_int, default=jobs, help=f"{text} (default: {jobs})"
    )


def _add_compare(sub: Any, jobs: int) -> None:
    from study.config import registered_backends
    from study.scenarios import SCENARIOS

    backends = registered_backends()
    solvers = tuple(dict.fromkeys(s for names in _solvers().values() for s in names))
    cmp_ = sub.add_parser("compare", help="run the study and write results + report")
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
        help="run only this solver (repeatable) with each selected backend that accepts it: "
        + "; ".join(f"{b}: {', '.join(s)}" for b, s in _solvers().items()),
    )
    cmp_.add_argument("--out", default="study-output", help="output directory")
    cmp_.add_argument("--config", help="TOML file with config sections")
    cmp_.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config key, e.g. monoped_leap.phi_target=-0.8",
    )
    cmp_.add_argument("--seed", type=int, help="root seed of the study's random draws")
    cmp_.add_argument("--quick", action="store_true", help="short study for smoke tests")
    cmp_.add_argument("--no-pdf", action="store_true", help="skip report.pdf")
    _add_jobs(cmp_, jobs, "parallel worker processes")
    cmp_.set_defaults(func=_compare)


def _add_sweep(sub: Any, jobs: int) -> None:
    sw = sub.add_parser("sweep", help="robustness sweep (resumable; local pool or Dask)")
    sw.add_argument("--config", required=True, help="sweep TOML file (see sweeps/example.toml)")
    sw.add_argument("--out", default="sweep-output", help="output directory")
    _add_jobs(sw, jobs, "worker processes (local pool or local Dask cluster)")
    sw.add_argument("--dask", choices=("local",), help="run on a local Dask cluster")
    sw.add_argument("--scheduler", help="address of an existing Dask scheduler, tcp://host:port")
    sw.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        help="seconds to wait for the Dask scheduler (default 10)",
    )
    sw.set_defaults(func=_sweep)


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command (choices from the registries)."""
    parser = _Parser(prog="python -m study", description=(__doc__ or "").split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    jobs = min(2, os.cpu_count() or 1)
    _add_compare(sub, jobs)

    lst = sub.add_parser("list", help="scenarios, backends, solvers and their availability")
    lst.set_defaults(func=_list)

    rep = sub.add_parser("report", help="re-render the report of an output directory")
    rep.add_argument("directory")
    rep.add_argument("--no-pdf", action="store_true", help="skip report.pdf")
    rep.set_defaults(func=_report)

    _add_sweep(sub, jobs)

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

    dif = sub.add_parser("diff", help="what differs between two compare outputs")
    dif.add_argument("a", metavar="DIR_A")
    dif.add_argument("b", metavar="DIR_B")
    dif.add_argument(
        "--tol",
        type=_nonnegative_float,
        default=0.0,
        help="numbers differ when |a - b| > tol * max(1, |a|, |b|) (default 0: exactly)",
    )
    dif.add_argument(
        "--no-config", action="store_true", help="compare the summaries only, not config.toml"
    )
    dif.set_defaults(func=_diff)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code (2 for user errors)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # argparse: --help (0) or a bad option (2, one line)
        return int(stop.code or 0)
    try:
        return int(args.func(args))
    except StudyError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (``... | head``): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
