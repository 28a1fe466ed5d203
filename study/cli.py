"""Command line: ``python -m study <command>``.

Commands
--------
compare
    Run the study (every scenario x applicable backend x solver x variant), then the timing
    pass in this process with the workers stopped (:func:`study.timing_pass.time_study`,
    ``--timing-repeats N``, 0 skips it), and write the results, ``timing.json``, figures,
    ``report.html`` and ``report.pdf`` to ``--out`` (default ``./study-output``): a missing
    or empty folder, or with ``--force`` an earlier compare output, whose files (and only
    those) are replaced (:mod:`study.outputs`). A trial that fails is a row with its reason;
    the study goes on.
list
    Scenarios and their variants, backends and their solvers, and whether each is available
    (and why not).
report DIR
    Re-render the report from stored results, without simulating (a sweep directory gets
    the sweep report).
sweep --config FILE.toml
    A robustness sweep (``study.sweep``): resumable SQLite store, local process pool or Dask;
    ``--dry-run`` (planned trials and a timed estimate), ``--limit N`` (a seeded subset),
    ``--retry-errors``.
bench
    Timing benchmarks in one process (``OPENBLAS_NUM_THREADS=1``), interleaved; prints a
    table of median / p90 / p99 / max [us] and, with ``--out DIR``, writes ``DIR/bench.json``.
diff DIR_A DIR_B [--tol T]
    The config keys and the non-timing summary values that differ between two ``compare``
    outputs (:mod:`study.diff`); exit code 0 when equal, 1 when not.

``python -m study`` without a command prints the usage on stderr and exits with code 2;
``--version`` prints the package version; every ``--help`` shows the defaults.

The choices of ``--scenario``, ``--backend`` and ``--solver`` come from the registries
(:data:`study.scenarios.SCENARIOS`, :func:`controllers.available_backends` and each
backend's ``solvers``). User errors (unknown names, bad config keys or values, malformed
TOML, unwritable paths, a PDF wanted without WeasyPrint or its system libraries:
:func:`reports.check_pdf`) print one line ``error: ...`` to stderr and exit with code 2,
before any work; there is no traceback. A file that cannot be written once the work started
is one line too (exit code 2; what was written before is kept). ``--jobs`` is capped by the
trials and the cores (said on one line of stderr when a ``--jobs`` given is lowered). Ctrl-C
(SIGINT) and SIGTERM stop the worker processes and print one line (exit codes 130 and 143);
workers die with the main process.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures.process import BrokenProcessPool
from importlib import metadata
from typing import TYPE_CHECKING, Any

from common.errors import StudyError
from common.files import write_atomic
from common.suggest import unknown_choice
from study.errors import UsageError
from study.outputs import OutputFolder, output_path, probe_writable
from study.workers import cores, worker_count

if TYPE_CHECKING:
    from study.config import StudyConfig

__all__ = ["build_parser", "main"]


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
    """Short defaults for smoke tests: the first solver of every backend, the first two
    variants of every scenario and at most :data:`QUICK_DRAWS` drawn starting conditions of
    a scenario that draws them."""
    from study.scenarios import SCENARIOS

    for name, section in config.sections.items():
        if section.select_key:
            keep = 2 if name in SCENARIOS else 1
            config = config.replace(name, **{section.select_key: section.selected[:keep]})
        draws = getattr(section.params, "draws", None)
        if isinstance(draws, int) and draws > QUICK_DRAWS:
            config = config.replace(name, draws=QUICK_DRAWS)
    return config


#: Drawn starting conditions per case with ``--quick``.
QUICK_DRAWS = 2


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


def _capped(args: argparse.Namespace, work: int) -> int:
    """Worker processes for ``work`` trials (:func:`study.workers.worker_count` of
    ``--jobs`` or its default); a ``--jobs`` given and lowered by the cap is said on one
    line of stderr (the default is capped silently)."""
    workers = worker_count(args.jobs or args.default_jobs, work)
    if args.jobs is not None and workers < args.jobs:
        print(
            f"--jobs {args.jobs}: {workers} worker process{'es' * (workers > 1)} "
            f"({work} trials, {cores()} cores)",
            file=sys.stderr,
        )
    return workers


def _phase_times(ends: dict[str, float]) -> str:
    """``"trials 14.0 s, timing pass 9.1 s, ..."`` from the clock readings at the start and
    at the end of each phase (in order)."""
    names, times = list(ends), list(ends.values())
    return ", ".join(f"{n} {b - a:.1f} s" for n, a, b in zip(names[1:], times, times[1:]))


def _compare(args: argparse.Namespace) -> int:
    from reports import ReportError, check_pdf, render_report
    from study.runner import plan_trials, run_study
    from study.timing_pass import time_study

    config = _compare_config(args)
    if not args.no_pdf:
        check_pdf()
    folder = OutputFolder.prepare(args.out, force=args.force)
    out = folder.path
    jobs = _capped(args, len(plan_trials(config)))
    bar = _bar("compare")

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    clock = time.perf_counter
    phases = {"start": clock()}  # when each phase ended: the wall time line below

    def timing_pass() -> Sequence[Mapping[str, Any]]:
        phases["trials"] = clock()
        timed = time_study(config, folder, args.timing_repeats)
        phases["timing pass"] = clock()
        return timed

    try:
        rows = run_study(
            config, folder, jobs=jobs, progress=progress, argv=sys.argv, timing=timing_pass
        )
    finally:
        if bar is not None:
            bar.close()
    phases["claims"] = clock()
    folder.claim("report.html", *(("report.pdf",) if not args.no_pdf else ()))
    try:
        rendered = render_report(out, pdf=not args.no_pdf, jobs=jobs)
    except ReportError as err:
        raise UsageError(f"{err}; the results are kept in {out}") from None
    phases["report"] = clock()
    folder.claim(*(str(p.relative_to(out)) for p in rendered.values()))
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "skipped", "failed", "error")}
    met = sum(bool(r["success"]) for r in rows if r["status"] == "ok")
    print(
        f"{len(rows)} trials: {counts['ok']} run, {counts['skipped']} skipped, "
        f"{counts['failed']} failed, {counts['error']} error; {met} met the task, "
        f"in {phases['report'] - phases['start']:.1f} s ({_phase_times(phases)})"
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
    from reports import ReportError, check_pdf, render_report

    if not args.no_pdf:
        check_pdf()
    try:
        out = render_report(args.directory, pdf=not args.no_pdf)
    except ReportError as err:
        raise UsageError(str(err)) from None
    print("wrote " + ", ".join(str(out[k]) for k in ("html", "pdf") if k in out))
    return 0


def _bench(args: argparse.Namespace) -> int:
    from study.bench import print_table, run_benchmarks

    out = probe_writable(args.out) if args.out is not None else None
    results = run_benchmarks(repeats=args.repeats, quick=args.quick)
    print_table(results)
    if out is not None:
        try:
            write_atomic(out / "bench.json", json.dumps(results, indent=1))
        except OSError as err:
            raise UsageError(f"cannot write {out / 'bench.json'} ({err.strerror})") from None
        print(f"wrote {out / 'bench.json'}")
    return 0


def _diff(args: argparse.Namespace) -> int:
    from study.diff import diff_outputs

    result = diff_outputs(args.a, args.b, tol=args.tol, config=not args.no_config)
    print(result.table())
    return 0 if result.equal else 1


def _sweep(args: argparse.Namespace) -> int:
    from study.sweep import load_sweep, run_sweep
    from study.sweep.spec import planned_count

    spec = load_sweep(args.config)
    planned = planned_count(spec)
    jobs = _capped(args, min(planned, args.limit or planned))
    if args.dry_run:
        return _dry_run(spec, args, jobs)
    client = _dask_client(args, jobs) if args.scheduler or args.dask else None
    try:
        out = probe_writable(args.out)
        bar = _bar("sweep")

        def progress(done: int, total: int, failures: int) -> None:
            if bar is not None:
                bar.total = total
                bar.update(done - bar.n)
                bar.set_postfix(failures=failures)

        try:
            outcome = run_sweep(
                spec,
                out,
                _executor_factory(client, jobs),
                progress,
                retry_errors=args.retry_errors,
                limit=args.limit,
            )
        finally:
            if bar is not None:
                bar.close()
    finally:
        if client is not None:
            _close_client(client)
    chosen = f" ({outcome.selected} selected by --limit)" if args.limit else ""
    print(
        f"{outcome.total} trials{chosen}: {outcome.skipped} already stored, {outcome.computed} "
        f"computed in {outcome.seconds:.1f} s, {outcome.errors} with status error; "
        f"results in {out / 'results.sqlite'}"
    )
    return 0


def _dry_run(spec: Any, args: argparse.Namespace, jobs: int) -> int:
    """``sweep --dry-run``: the planned trials, those stored and to run, and an estimate of
    the time from one timed trial per cell (nothing is stored)."""
    from study.sweep import estimate_sweep

    plan = estimate_sweep(spec, output_path(args.out), args.limit, args.retry_errors)
    chosen = f", {plan.selected} selected by --limit" if args.limit else ""
    print(
        f"{plan.planned} trials planned{chosen}: {plan.stored} already stored, {plan.todo} "
        f"to run; about {plan.seconds / jobs:.1f} s on {jobs} worker process"
        f"{'es' * (jobs > 1)} (one timed trial per cell: {plan.sample})"
    )
    return 0


def _dask_client(args: argparse.Namespace, jobs: int) -> Any:
    """A Dask client: of the scheduler at ``--scheduler`` (connected within ``--timeout``
    seconds, whatever listens there) or of a local cluster of ``jobs`` workers."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UsageError("Dask needs distributed: pip install 'anchoring-study[dask]'") from None
    if not args.scheduler:
        cluster = LocalCluster(
            n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None
        )
        return Client(cluster)
    where = f"--scheduler {args.scheduler}"
    result: dict[str, Any] = {}

    def connect() -> None:  # in a thread: a non-Dask listener never finishes the handshake
        try:
            result["client"] = Client(args.scheduler, timeout=args.timeout)
        except Exception as err:
            result["error"] = err

    thread = threading.Thread(target=connect, name="dask-connect", daemon=True)
    thread.start()
    thread.join(args.timeout + 1.0)
    if "client" in result:
        return result["client"]
    err = result.get("error")
    if isinstance(err, ValueError):
        raise UsageError(f"{where}: not a scheduler address, e.g. tcp://host:8786 ({err})")
    cause = f" ({' '.join(str(err).split())})" if err is not None else ""
    raise UsageError(f"{where}: no answer within {args.timeout:g} s{cause}")


def _close_client(client: Any) -> None:
    cluster = getattr(client, "cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


def _executor_factory(client: Any, jobs: int) -> Callable[[], Any] | None:
    """A concurrent.futures executor factory: the Dask client's, a process pool of ``jobs``
    workers (:func:`study.workers.process_pool`), or None (this process)."""
    if client is not None:
        return lambda: client.get_executor(pure=False)
    if jobs > 1:
        from study.workers import process_pool

        return lambda: process_pool(jobs)
    return None


def _integer(text: str, low: int = 1) -> int:
    """``text`` as an integer >= ``low`` (argparse's error otherwise)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"{value} is out of range; allowed: >= {low}")
    return value


def _positive_int(text: str) -> int:
    return _integer(text)


def _bounded_int(high: int, low: int = 1) -> Callable[[str], int]:
    """An argparse type: an integer from ``low`` to ``high``."""

    def parse(text: str) -> int:
        value = _integer(text, low)
        if value > high:
            raise argparse.ArgumentTypeError(f"{value} is out of range; allowed: {low} to {high}")
        return value

    return parse


def _nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"{value:g} is out of range; allowed: >= 0")
    return value


#: Longest ``--timeout`` accepted [s].
MAX_TIMEOUT = 3600.0
#: Most ``bench --repeats`` (one float per sample and benchmark).
MAX_REPEATS = 1_000_000
#: ``compare --timing-repeats`` by default: the [min, max] interval over 2 repeats covers
#: the median of a per-repeat statistic with probability 1 - 2^-1 = 50 %; the default
#: study's pass then takes about 7 s of CPU here (10 s at 3 repeats).
COMPARE_TIMING_REPEATS = 2
#: Most ``compare --timing-repeats`` (each repeat replays every trial twice).
MAX_TIMING_REPEATS = 1000


def _timeout(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and 0 < value <= MAX_TIMEOUT):
        raise argparse.ArgumentTypeError(
            f"{value:g} is out of range; allowed: > 0 and <= {MAX_TIMEOUT:g} s"
        )
    return value


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's default in its help, except where there is none to show (a flag
    off by default, an option without a default: their help says what happens)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit code 2, no usage dump), "did you mean" for
    every choice (subcommands included) and the defaults in every ``--help``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"error: {self.prog}: {message}\n")

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        choices = action.choices
        if choices is not None and value not in choices:
            kind = action.dest if action.dest != argparse.SUPPRESS else "choice"
            raise argparse.ArgumentError(action, unknown_choice(kind, value, choices))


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
        "--jobs",
        type=_positive_int,
        help=f"{text}, capped by the trials and the cores (default: {jobs}); a --jobs the "
        "cap lowers is said on one line of stderr",
    )
    parser.set_defaults(default_jobs=jobs)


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
        help=f"run only this scenario (repeatable): {', '.join(SCENARIOS)} (default: "
        "study.scenarios of the config)",
    )
    cmp_.add_argument(
        "--backend",
        action="append",
        type=_choice("backend", backends),
        help=f"run only this backend (repeatable): {', '.join(backends)} (default: "
        "study.backends of the config)",
    )
    cmp_.add_argument(
        "--solver",
        action="append",
        type=_choice("solver", solvers),
        help="run only this solver (repeatable) with each selected backend that accepts it: "
        + "; ".join(f"{b}: {', '.join(s)}" for b, s in _solvers().items())
        + " (default: <backend>.solvers of the config)",
    )
    cmp_.add_argument(
        "--out",
        default="study-output",
        help="output folder: missing or empty (results are never mixed), or an earlier "
        "compare output with --force",
    )
    cmp_.add_argument(
        "--force",
        action="store_true",
        help="replace an earlier compare output in --out: the files it wrote (listed in "
        "its outputs.json) are removed first, any other file is kept",
    )
    cmp_.add_argument(
        "--config", help="TOML file with config sections (default: the built-in defaults)"
    )
    cmp_.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config key, e.g. monoped_leap.phi_target=-0.8",
    )
    cmp_.add_argument(
        "--seed",
        type=int,
        help="root seed of the study's random draws (default: study.seed of the config)",
    )
    cmp_.add_argument("--quick", action="store_true", help="short study for smoke tests")
    cmp_.add_argument("--no-pdf", action="store_true", help="skip report.pdf")
    cmp_.add_argument(
        "--timing-repeats",
        type=_bounded_int(MAX_TIMING_REPEATS, low=0),
        default=COMPARE_TIMING_REPEATS,
        metavar="N",
        help="timed replays of every trial's controller in the timing pass after the trials "
        "(one process, the workers stopped; timing.json, timing.csv); 0 skips it",
    )
    _add_jobs(cmp_, jobs, "parallel worker processes")
    cmp_.set_defaults(func=_compare)


def _add_sweep(sub: Any, jobs: int) -> None:
    sw = sub.add_parser("sweep", help="robustness sweep (resumable; local pool or Dask)")
    sw.add_argument("--config", required=True, help="sweep TOML file (see sweeps/example.toml)")
    sw.add_argument(
        "--out",
        default="sweep-output",
        help="output folder (resumable: a rerun computes only what is not stored)",
    )
    _add_jobs(sw, jobs, "worker processes (local pool or local Dask cluster)")
    sw.add_argument("--dask", choices=("local",), help="run on a local Dask cluster")
    sw.add_argument("--scheduler", help="address of an existing Dask scheduler, tcp://host:port")
    sw.add_argument(
        "--timeout",
        type=_timeout,
        default=10.0,
        help=f"seconds to wait for the Dask scheduler, up to {MAX_TIMEOUT:g}",
    )
    sw.add_argument(
        "--retry-errors",
        action="store_true",
        help="run the trials stored with status error again",
    )
    sw.add_argument(
        "--dry-run",
        action="store_true",
        help="print the planned trials, those already stored and an estimate of the time "
        "(one timed trial per cell); store nothing",
    )
    sw.add_argument(
        "--limit",
        type=_positive_int,
        metavar="N",
        help="run only N trials of the plan, a subset drawn with the sweep's seed (the same "
        "every time; for smoke tests)",
    )
    sw.set_defaults(func=_sweep)


def _version() -> str:
    """The installed version of the package (``anchoring-study``)."""
    try:
        return metadata.version("anchoring-study")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command (choices from the registries)."""
    parser = _Parser(prog="python -m study", description=(__doc__ or "").split("\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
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
        type=_bounded_int(MAX_REPEATS),
        default=2000,
        help=f"samples per micro-benchmark, up to {MAX_REPEATS}",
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
        help="numbers differ when |a - b| > tol * max(1, |a|, |b|) (0: exactly)",
    )
    dif.add_argument(
        "--no-config", action="store_true", help="compare the summaries only, not config.toml"
    )
    dif.set_defaults(func=_diff)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C's KeyboardInterrupt (the same clean-up
    runs: workers stopped, finished results kept)."""


def _terminate(signum: int, frame: Any) -> None:
    raise Terminated


def _kept(args: argparse.Namespace) -> str:
    """Where the finished trials of an interrupted ``compare`` or ``sweep`` are."""
    if args.func is _compare:
        return f"; the finished trials are kept in {args.out} (--force runs it again)"
    if args.func is _sweep:
        return f"; every finished trial is stored in {args.out}: run the same command to resume"
    return ""


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code (2 for user errors, 130 after SIGINT, 143
    after SIGTERM)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # argparse: --help, --version (0) or a bad option (2, one line)
        return int(stop.code or 0)
    if args.command is None:  # no command: what there is to run, on stderr, exit code 2
        parser.print_help(sys.stderr)
        return 2
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main else None
    try:
        return int(args.func(args))
    except StudyError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except Terminated:
        print(f"terminated (SIGTERM){_kept(args)}", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"interrupted{_kept(args)}", file=sys.stderr)
        return 130
    except BrokenProcessPool as err:  # a worker was killed (out of memory, a signal)
        print(f"error: a worker process died ({err}){_kept(args)}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # the reader went away (``... | head``): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)
