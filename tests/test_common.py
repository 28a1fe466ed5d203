"""Layer 0: the did-you-mean helper, the TOML reader/writer and atomic file writes."""

from __future__ import annotations

import math
import os
import tomllib

import pytest

from common.errors import ParameterError
from common.files import write_atomic
from common.suggest import closest, did_you_mean, unknown_choice
from common.toml import MAX_TOML_BYTES, read_toml, toml_value


def test_suggestions_cover_typos_and_case():
    assert closest("decoupld", ["decoupled", "mpc"]) == "decoupled"
    assert closest("MPC", ["decoupled", "mpc"]) == "mpc"  # case only: always suggested
    assert closest("zzz", ["decoupled", "mpc"]) is None
    assert did_you_mean("zzz", ["mpc"]) == ""
    assert unknown_choice("backend", "mpcc", ["mpc", "decoupled"]) == (
        "unknown backend 'mpcc'; did you mean 'mpc'? (allowed: mpc, decoupled)"
    )


@pytest.mark.parametrize(
    "value",
    [
        'quote " backslash \\ tab \t newline \n bell \x07 del \x7f',
        "plain",
        1.5,
        -3,
        True,
        [1.0, 2.5],
        ["a\nb", "c"],
        1e308,
        math.inf,
    ],
)
def test_toml_values_read_back_unchanged(value):
    assert tomllib.loads(f"k = {toml_value(value)}")["k"] == value


def test_toml_nan_reads_back_as_nan():
    assert math.isnan(tomllib.loads(f"k = {toml_value(math.nan)}")["k"])


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "no such file"),
        ("DIR", "is a directory"),
        (b"\x00\x01\x02", "binary data"),
        (b"k = '\xff'", "not UTF-8 text"),
        (b"[a\n", "malformed TOML"),
        (b"k = 1\n" * (MAX_TOML_BYTES // 6 + 1), "larger than"),
    ],
)
def test_unreadable_toml_is_one_line_naming_the_file(tmp_path, content, message):
    path = tmp_path / "c.toml"
    if content == "DIR":
        path.mkdir()
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(ParameterError) as info:
        read_toml(path, "--config")
    text = str(info.value)
    assert text.startswith(f"--config {path}") and message in text and "\n" not in text


def test_a_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "c.toml"
    path.write_bytes("\ufeff[study]\nseed = 1\n".encode())
    assert read_toml(path, "--config") == {"study": {"seed": 1}}


def test_atomic_write_replaces_a_link_not_its_target(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    link = tmp_path / "out.txt"
    os.symlink(target, link)
    write_atomic(link, "new")
    assert target.read_text() == "keep me"
    assert not link.is_symlink() and link.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt", "precious.txt"]


def test_atomic_writes_get_the_ordinary_permissions(tmp_path):
    """Readable like any file the user creates (umask applied), not mkstemp's 0600."""
    umask = os.umask(0o022)
    try:
        path = write_atomic(tmp_path / "report.html", "x")
    finally:
        os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o644


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    from common.files import write_atomic_with

    path = tmp_path / "summary.csv"
    path.write_text("old")

    def fail(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic_with(path, fail)
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["summary.csv"]
