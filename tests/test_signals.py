"""Signals and processes (issue 14): SIGTERM, SIGINT and SIGKILL of ``compare`` and ``sweep``
mid-run, in a subprocess with its own process group.

SIGTERM and SIGINT stop the worker processes, print one line and exit with 143 / 130; a
SIGKILL of the main process alone takes its workers with it (no orphans, checked in
``/proc``); in every case what finished is recorded whole and nothing is mixed. Also: two
sweeps on one folder (the second refuses at once), and ``--scheduler`` pointed at a
listener that is not Dask gives up after ``--timeout``.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from helpers import ENV, ROOT, one_line_error, run_main

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")

#: Trials slow enough (40 RK4 substeps per control step, Python paths) to signal a run midway.
SLOW = "monoped_leap.substeps=40"


def start(*args: str) -> subprocess.Popen:
    """``python -m study ARGS`` in a new session (its own process group), on the Python
    reference paths (``ANCHORING_COMPILED=0``): trials as slow as the stops need, however
    fast the compiled paths get."""
    return subprocess.Popen(
        [sys.executable, "-m", "study", *args],
        cwd=ROOT,
        env={**ENV, "ANCHORING_COMPILED": "0"},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _stat(pid: int) -> list[str] | None:
    """Fields of /proc/PID/stat after the command name (state first), None if gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[1].split()


def children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            fields = _stat(int(entry.name))
            if fields is not None and int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def running(pids: list[int]) -> list[int]:
    """Those of ``pids`` that still run (a zombie waiting to be reaped does not)."""
    return [p for p in pids if (f := _stat(p)) is not None and f[0] != "Z"]


def in_group(pgid: int) -> list[int]:
    """The running processes of process group ``pgid``."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            fields = _stat(int(entry.name))
            if fields is not None and fields[0] != "Z" and int(fields[3]) == pgid:
                out.append(int(entry.name))
    return out


def wait_until(condition: Callable[[], object], timeout: float = 120.0) -> None:
    deadline = time.time() + timeout
    while not condition():
        assert time.time() < deadline, "timed out"
        time.sleep(0.05)


def no_orphans(proc: subprocess.Popen, workers: list[int]) -> None:
    """Within a few seconds no worker of the dead ``proc`` and nothing of its group runs."""
    deadline = time.time() + 15
    while (running(workers) or in_group(proc.pid)) and time.time() < deadline:
        time.sleep(0.05)
    assert not running(workers), f"orphaned workers: {running(workers)}"
    assert not in_group(proc.pid)


def stop(proc: subprocess.Popen, sig: int, ready: Callable[[], bool]) -> tuple[list[int], str]:
    """Once ``ready()`` and the workers run, send ``sig``: SIGINT to the whole process group
    (as Ctrl-C at a terminal does: the workers get it too), SIGTERM and SIGKILL to the main
    process only. Returns the workers seen and the main process's stderr."""
    wait_until(lambda: (ready() and len(children(proc.pid)) >= 2) or proc.poll() is not None)
    assert proc.poll() is None, proc.communicate()
    workers = children(proc.pid)
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)
    else:
        os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=60)
    return workers, err


def check_stop_line(sig: int, code: int, err: str) -> None:
    if sig == signal.SIGKILL:
        assert code == -signal.SIGKILL
        return
    assert code == {signal.SIGTERM: 143, signal.SIGINT: 130}[sig]
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    word = "terminated (SIGTERM)" if sig == signal.SIGTERM else "interrupted"
    assert lines[0].startswith(word)


SIGNALS = [signal.SIGTERM, signal.SIGINT, signal.SIGKILL]


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_compare_stopped_mid_run_keeps_whole_records_and_no_workers(sig, tmp_path):
    out = tmp_path / "o"
    proc = start(
        "compare", "--scenario", "monoped_leap", "--backend", "traction_qp", "--solver", "daqp",
        "--backend", "mpc", "--set", SLOW, "--no-pdf", "--jobs", "2", "--out", str(out),
    )  # fmt: skip
    summary = out / "summary.json"
    workers, err = stop(proc, sig, lambda: summary.exists() and summary.read_text() != "[]")
    check_stop_line(sig, proc.returncode, err)
    no_orphans(proc, workers)
    rows = json.loads(summary.read_text())  # written atomically: always whole
    assert 1 <= len(rows) < 7, "stopped in the middle"
    ran = {"__".join(p for p in (r["scenario"], r["backend"], r["solver"], r["variant"]) if p)
           for r in rows if r["status"] == "ok"}  # fmt: skip
    written = {p.stem for p in (out / "trajectories").iterdir() if p.suffix == ".csv"}
    assert ran <= written  # every recorded trial has its trajectory
    if sig != signal.SIGKILL:  # a handled signal never splits a record
        assert written == ran
    assert not (out / "report.html").exists()


SWEEP = """
[sweep]
scenario = "monoped_leap"
backends = ["traction_qp:daqp"]
variants = ["improved"]
[sweep.grid]
"mismatch.mass" = [-0.2, -0.1, 0.0, 0.1, 0.2, 0.3]
[base]
"monoped_leap.substeps" = 100  # slow enough to stop mid-run (on start()'s Python paths)
"""


def stored(db: Path) -> list[tuple[str, str]]:
    """(key, status) of the stored trials; none while the store does not exist yet."""
    if not db.exists():
        return []
    con = sqlite3.connect(db)
    try:
        return con.execute("SELECT key, status FROM trials").fetchall()
    except sqlite3.DatabaseError:
        return []
    finally:
        con.close()


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_sweep_stopped_mid_run_keeps_what_finished_and_no_workers(sig, tmp_path, capsys):
    """... and, while the first sweep writes, a second one on the same folder refuses at
    once with one line (SIGTERM case: the first then resumes to the full plan, each trial
    stored once)."""
    cfg = tmp_path / "s.toml"
    cfg.write_text(SWEEP)
    out = tmp_path / "o"
    db = out / "results.sqlite"
    args = ["sweep", "--config", str(cfg), "--out", str(out), "--jobs", "2"]
    proc = start(*args)
    if sig == signal.SIGTERM:  # the concurrent sweep: refused while the first one writes
        wait_until(lambda: len(stored(db)) >= 1 or proc.poll() is not None)
        code, _, err = run_main(capsys, *args)
        assert "another sweep is writing there now" in one_line_error(code, err)
    workers, err = stop(proc, sig, lambda: len(stored(db)) >= 1)
    check_stop_line(sig, proc.returncode, err)
    no_orphans(proc, workers)
    before = stored(db)
    assert 1 <= len(before) < 6 and all(status == "ok" for _, status in before)
    if sig == signal.SIGTERM:
        code, out_text, err = run_main(capsys, *args[:-2], "--jobs", "1")
        assert code == 0, err
        assert f"{len(before)} already stored, {6 - len(before)} computed" in out_text
        after = stored(db)
        assert len(after) == len({k for k, _ in after}) == 6


def test_a_scheduler_that_is_not_dask_honours_the_timeout(tmp_path):
    """A listener that accepts connections and never speaks: one line after --timeout."""
    pytest.importorskip("distributed")
    cfg = tmp_path / "s.toml"
    cfg.write_text(SWEEP)
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)  # the kernel completes the handshakes; nobody ever answers
        port = listener.getsockname()[1]
        started = time.time()
        proc = subprocess.run(
            [sys.executable, "-m", "study", "sweep", "--config", str(cfg), "--out",
             str(tmp_path / "o"), "--scheduler", f"tcp://127.0.0.1:{port}", "--timeout", "1"],
            cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    assert "no answer within 1 s" in one_line_error(proc.returncode, proc.stderr)
    assert time.time() - started < 30
    assert not (tmp_path / "o").exists()


_HOLD = """
import signal, sys, threading, time
from study.workers import uninterrupted

def handled(signum, frame):
    print("handled", flush=True)
    sys.exit(3)

signal.signal(signal.SIGTERM, handled)
threading.Thread(target=lambda: time.sleep(30), daemon=True).start()  # as a pool's threads
with uninterrupted():
    print("ready", flush=True)
    time.sleep(1.0)
    print("recorded", flush=True)
time.sleep(5)
"""


def test_a_signal_to_the_process_waits_for_the_held_block_with_other_threads_running():
    """The kernel hands a process-directed SIGTERM to a thread that does not block it; the
    held block still ends before the handler runs (regression: a pthread_sigmask hold let
    the handler run inside the block when a pool's threads were alive)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLD], cwd=ROOT, env=ENV, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    os.kill(proc.pid, signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    assert out.split() == ["recorded", "handled"] and proc.returncode == 3


_BOTH = """
import os, signal, sys
from study.workers import uninterrupted

def interrupted(signum, frame):
    print("int", flush=True)
    raise KeyboardInterrupt

def terminated(signum, frame):
    print("term", flush=True)
    sys.exit(3)

signal.signal(signal.SIGINT, interrupted)
signal.signal(signal.SIGTERM, terminated)
with uninterrupted():
    os.kill(os.getpid(), signal.SIGINT)
    os.kill(os.getpid(), signal.SIGTERM)
    print("recorded", flush=True)
"""


def test_a_sigterm_held_with_a_sigint_is_not_dropped():
    """Both held in one block: SIGTERM's handler runs (first), not only SIGINT's, whose
    KeyboardInterrupt would end the re-raising."""
    proc = subprocess.run(
        [sys.executable, "-c", _BOTH], cwd=ROOT, env=ENV, capture_output=True, text=True,
        timeout=30,
    )  # fmt: skip
    assert proc.stdout.split() == ["recorded", "term"] and proc.returncode == 3, proc.stderr
