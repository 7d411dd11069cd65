"""The output-path rule at write time (``steadyaim.io.files.open_output``): every writer of
the package opens its files through it, so a device, FIFO, socket, directory or dangling
link sitting at an output path — also one planted at a name a command derives inside an
output directory, after the start-up check — is never written into or replaced.

Oracle: ``os.lstat``/``os.stat`` of the path before and after (the kind of file and its
content), the exit code and the one-line message of the CLI."""

from __future__ import annotations

import os
import socket
import stat

import pytest

from steadyaim._validate import InputError
from steadyaim.cli import main
from steadyaim.io.files import open_output, write_output


def _fifo(p):
    os.mkfifo(p)
    return p


def _sock(p):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(p))
    s.close()
    return p


def _dir(p):
    p.mkdir()
    return p


def _dev_link(p):
    p.symlink_to("/dev/full")
    return p


def _dangling(p):
    p.symlink_to(p.parent / "nowhere" / "x")
    return p


@pytest.mark.parametrize("make, kind", [
    (_fifo, "FIFO"), (_sock, "socket"), (_dir, "directory"), (_dev_link, "device"),
    (_dangling, "dangling"),
])
def test_no_writer_opens_what_is_not_a_regular_file(tmp_path, make, kind):
    p = make(tmp_path / "out.csv")
    before = os.lstat(p)
    with pytest.raises(InputError, match=kind):
        open_output(p, "w", "--out")
    after = os.lstat(p)
    assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode)
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)
    assert not (tmp_path / "nowhere").exists()


def test_a_regular_file_is_truncated_and_a_link_to_one_keeps_the_link(tmp_path):
    f = tmp_path / "a.txt"
    f.write_text("a much longer old content\n")
    link = tmp_path / "l.txt"
    link.symlink_to(f)
    write_output(link, "new\n")
    assert link.is_symlink() and f.read_text() == "new\n"
    write_output(tmp_path / "b.bin", b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"


@pytest.mark.parametrize("make", [_fifo, _dev_link])
def test_a_file_planted_inside_an_output_directory_is_not_written(tmp_path, capsys, make):
    """``simulate --out DIR`` derives DIR/flight.csv: a FIFO there used to hang the command
    (the write blocked for a reader), a link to a device took the time series."""
    from conftest import DATA

    d = tmp_path / "out"
    d.mkdir()
    planted = make(d / "flight.csv")
    before = os.lstat(planted)
    weak = DATA.parents[1] / "src/steadyaim/scenarios/weak.toml"
    rc = main(["simulate", str(weak), "--duration", "1", "--out", str(d)])
    err = capsys.readouterr().err
    assert rc == 2 and "flight.csv" in err and err.count("\n") == 1
    assert stat.S_IFMT(os.lstat(planted).st_mode) == stat.S_IFMT(before.st_mode)
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)
