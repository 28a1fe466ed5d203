"""What the tests of the command line and of result folders share: the command in a
subprocess or in this process, the check of a one-line user error, writing a file."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from study.cli import main

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "CI": "1", "PYTHONPATH": str(ROOT)}


def study(*args: str, cwd: Path | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    """``python -m study ARGS`` in a subprocess (this checkout first on its path)."""
    return subprocess.run(
        [sys.executable, "-m", "study", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ENV,
        cwd=cwd or ROOT,
    )


def run_main(capsys, *args: str) -> tuple[int, str, str]:
    """``study.cli.main(args)`` in this process: (exit code, stdout, stderr)."""
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_line_error(code: int, err: str) -> str:
    """The single stderr line of a user error (exit code 2, no traceback)."""
    assert code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def write_file(path: Path, content: str | bytes) -> Path:
    """Write text or bytes to ``path``; returns it."""
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path
