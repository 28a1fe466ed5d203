"""A kernel is compiled by one process of the machine at a time (plants.compile_lock): a
process that needs a kernel another is compiling waits, then loads the other's machine code
from numba's disk cache instead of compiling it again."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import textwrap
import time

import pytest
from helpers import ROOT

pytest.importorskip("numba")

MODULE = textwrap.dedent(
    """
    from plants.kernels import njit

    @njit
    def twice(x):
        return 2.0 * x
    """
)
CALL = (
    "import kmod; v = kmod.twice(2.0); "
    "print(v, sum(kmod.twice.stats.cache_hits.values()), "
    "sum(kmod.twice.stats.cache_misses.values()))"
)


def _env(tmp_path, lock_tmp) -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": os.pathsep.join((str(tmp_path), str(ROOT))),
        "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
        "TMPDIR": str(lock_tmp),
    }


def test_a_process_waits_for_the_compiling_one_and_loads_its_code(tmp_path):
    (tmp_path / "kmod.py").write_text(MODULE)
    locks = tmp_path / "locks"
    locks.mkdir()
    folder = locks / f"anchoring-study-numba-{os.getuid()}"
    folder.mkdir()
    with open(folder / "kmod.twice.lock", "a") as held:  # as a process compiling it
        fcntl.flock(held, fcntl.LOCK_EX)
        waiting = subprocess.Popen(
            [sys.executable, "-c", CALL],
            env=_env(tmp_path, locks),
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            text=True,
        )
        time.sleep(1.5)
        assert waiting.poll() is None, "compiled while another process held the lock"
        # the "other process" compiles and fills the cache (its own lock folder: no wait)
        other = tmp_path / "other-locks"
        other.mkdir()
        first = subprocess.run(
            [sys.executable, "-c", CALL],
            env=_env(tmp_path, other),
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert first.stdout.split() == ["4.0", "0", "1"], first.stderr
    out, _ = waiting.communicate(timeout=120)
    assert out.split() == ["4.0", "1", "0"]  # loaded from the cache, not compiled


def test_horizon_backends_are_built_first_then_each_other_backends_first_trial():
    """compare's workers first build each horizon backend (its constructor compiles the
    MPC's kernels), take one trial of every other backend before the rest and the horizon
    backends' trials last (study.runner.submission_order), so on a cold cache they compile
    different kernels and no worker waits for the MPC's."""
    from study.runner import Trial, submission_order

    backends = ["decoupled", "decoupled", "traction_qp", "mpc", "oracle", "mpc", "traction_qp"]
    trials = [Trial("monoped_leap", b, "riccati" * (b == "mpc"), "") for b in backends]
    plan = submission_order(trials)
    assert plan.warm == [3]  # the first mpc trial's backend, built alone
    assert plan.order == [0, 2, 4, 1, 6, 3, 5]
    assert sorted(plan.order) == list(range(len(trials)))  # every trial once


def test_the_cache_folder_changes_with_any_kernel_module_and_only_with_them(tmp_path):
    """numba keys a kernel on its own file only; the project's cache folder is keyed by
    every kernel module, so changing a callee's file cannot leave a caller stale."""
    from plants.kernels import kernel_sources_key

    for rel, text in {
        "plants/a.py": "from plants.kernels import njit\n",
        "controllers/b.py": "# njit kernels here\n",
        "controllers/plain.py": "x = 1\n",
    }.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    key = kernel_sources_key(tmp_path)
    (tmp_path / "controllers/plain.py").write_text("x = 2\n")  # no kernel: same key
    assert kernel_sources_key(tmp_path) == key
    (tmp_path / "controllers/b.py").write_text("# njit kernels here, changed\n")
    assert kernel_sources_key(tmp_path) != key


def test_numba_caches_in_the_keyed_folder_unless_told_otherwise(tmp_path):
    code = "import numba, plants.kernels as k; print(numba.config.CACHE_DIR, k.cache_folder())"
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path), "PYTHONPATH": str(ROOT)}
    env.pop("NUMBA_CACHE_DIR", None)
    used, expected = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert used == expected and expected.startswith(str(tmp_path / "anchoring-study" / "numba"))
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    used = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()[0]
    assert used == str(tmp_path / "mine")
