"""Damaged real logs are reported as what they are (issue 11, item 6), and library chatter
stays out of stdout: truncated / too short .tlog, corrupted .bin, corrupted vs truncated ULog.

Each case damages a real shared log with fixed bytes (seeded), checks what the loader still
gives against the undamaged log, and reads the command's output at the file-descriptor
level (``capfd``): pymavlink's compiled indexer writes to fd 2 directly.
"""

from __future__ import annotations

import gc
import json
import os
import warnings

import numpy as np
import pytest

from steadyaim.cli import main
from steadyaim.io.logs import LogFormatError, load_log

TLOG = "ardupilot/fs-batt.tlog"
PILOT = "ardupilot/pilot_0004.bin"
ULOG = "px4/sample_log_small.ulg"


def _damaged(src, dst, at, n, seed=7):
    b = bytearray(src.read_bytes())
    b[at : at + n] = np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes()
    dst.write_bytes(bytes(b))
    return dst


def _json_only(capfd):
    out, err = capfd.readouterr()
    return json.loads(out), err


def test_truncated_tlog_gives_what_it_holds_and_a_truncation_warning(data_dir, tmp_path, capfd):
    full = load_log(data_dir / TLOG)
    raw = (data_dir / TLOG).read_bytes()
    p = tmp_path / "cut.tlog"
    p.write_bytes(raw[:30001])
    log = load_log(p)
    assert 0 < len(log) < len(full)
    np.testing.assert_array_equal(log.time, full.time[: len(log)])
    assert any("truncated" in w for w in log.warnings)
    assert main(["info", str(p), "--json"]) == 0
    d, err = _json_only(capfd)
    assert any("truncated" in w for w in d["warnings"]) and err == ""
    # the undamaged file says nothing of the kind
    assert not any("truncat" in w or "corrupt" in w for w in full.warnings)


@pytest.mark.parametrize("size", [20, 100])
def test_very_short_tlog_is_one_line_error_not_a_pymavlink_internal(data_dir, tmp_path, capfd,
                                                                      size):
    p = tmp_path / "short.tlog"
    p.write_bytes((data_dir / TLOG).read_bytes()[:size])
    with pytest.raises(LogFormatError, match="too short or damaged") as e:
        load_log(p)
    assert "_instance_field" not in str(e.value)
    assert main(["info", str(p)]) == 2
    out, err = capfd.readouterr()
    assert err.count("\n") == 1 and str(p) in err and "Traceback" not in err and out == ""


def test_corrupted_bin_reports_the_corruption_and_keeps_stderr_clean(data_dir, tmp_path, capfd):
    p = _damaged(data_dir / PILOT, tmp_path / "corrupt.bin", 500_000, 200)
    full = load_log(data_dir / PILOT)
    capfd.readouterr()
    log = load_log(p)
    out, err = capfd.readouterr()
    assert "bad header" not in err and out == ""  # captured, not printed
    w = [x for x in log.warnings if "corrupted log" in x]
    assert w and "500" in w[0]  # where: between offsets 4999xx and 500xxx
    # records outside the damaged 200 bytes are all there
    assert len(log) >= len(full) - 2
    assert main(["info", str(p), "--json"]) == 0
    d, err = _json_only(capfd)
    assert any("corrupted log" in x for x in d["warnings"]) and "bad header" not in err


def test_ulog_corrupted_mid_file_is_called_corrupted_not_truncated(data_dir, tmp_path, capfd):
    p = _damaged(data_dir / ULOG, tmp_path / "corrupt.ulg", 300_000, 64)
    full = load_log(data_dir / ULOG)
    capfd.readouterr()
    log = load_log(p)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert any("ULog corrupted" in w for w in log.warnings)
    assert not any("truncat" in w or "mid-message" in w for w in log.warnings)
    assert 0.9 * len(full) < len(log) <= len(full)
    assert main(["info", str(p), "--json"]) == 0
    d, _ = _json_only(capfd)  # pure JSON on stdout: pyulog's prints were captured
    assert any("corrupted" in w for w in d["warnings"])
    # a truncated ULog is still called truncated
    cut = tmp_path / "cut.ulg"
    cut.write_bytes((data_dir / ULOG).read_bytes()[:500_001])
    assert any("truncated" in w for w in load_log(cut).warnings)


def test_every_loader_keeps_stdout_clean_for_json(data_dir, capfd):
    for rel in (TLOG, PILOT, ULOG, "dji/phantom4pro_flight_part1.csv",
                "ardupilot/ac311_nan_first671.log"):
        assert main(["info", str(data_dir / rel), "--json"]) == 0
        d, err = _json_only(capfd)
        assert d["attitude_samples"] > 0 and err == ""


def test_progress_bar_reaches_the_terminal_and_not_the_warnings(data_dir, monkeypatch):
    # the loaders capture fds 1 and 2 while pymavlink parses; the bar is drawn on a duplicate
    # of the terminal's descriptor, so it is neither swallowed nor turned into a warning
    import os
    import sys

    from steadyaim.cli.info import load_with_progress

    master, slave = os.openpty()
    tty = os.fdopen(slave, "w")
    monkeypatch.setattr(sys, "stderr", tty)
    log, _ = load_with_progress(str(data_dir / PILOT), quiet=False)
    tty.flush()
    os.set_blocking(master, False)
    seen = os.read(master, 65536).decode("utf-8", "replace")
    tty.close()
    os.close(master)
    assert "parsing:" in seen and "/100 [" in seen
    assert not any("reported" in w for w in log.warnings)


def test_loading_in_threads_restores_stdout_stderr_and_fds(data_dir, tmp_path):
    # the fd capture is process-wide: threads loading at once share it, and the last one out
    # restores the terminal (a naive per-call dup2 would leave fd 2 on a deleted temp file)
    import os
    import sys
    from concurrent.futures import ThreadPoolExecutor

    bad = _damaged(data_dir / PILOT, tmp_path / "corrupt.bin", 500_000, 200)
    paths = [data_dir / TLOG, bad, data_dir / ULOG, data_dir / PILOT] * 2
    before = (sys.stdout, sys.stderr, os.fstat(1).st_ino, os.fstat(2).st_ino)
    with ThreadPoolExecutor(4) as ex:
        logs = list(ex.map(load_log, paths))
    assert (sys.stdout, sys.stderr, os.fstat(1).st_ino, os.fstat(2).st_ino) == before
    for p, log in zip(paths, logs):
        assert len(log) == len(load_log(p))
        assert any("corrupted log" in w for w in log.warnings) == (p == bad)


def test_truncated_center_prefix_gives_what_it_holds(data_dir, tmp_path):
    src = data_dir / "ardupilot/center_0003_first200k.bin"
    full = load_log(src)
    p = tmp_path / "cut.bin"
    p.write_bytes(src.read_bytes()[:150_007])  # inside a record
    log = load_log(p)
    assert 0 < len(log) < len(full)
    np.testing.assert_array_equal(log.time, full.time[: len(log)])
    assert any("truncated" in w or "mid-record" in w for w in log.warnings)


@pytest.mark.parametrize("seed", range(12))
def test_info_json_stays_pure_json_on_corrupted_ulogs(data_dir, tmp_path, capfd, seed):
    # issue 11: pyulog printed "File corruption detected" on stdout before the JSON for 14 of
    # 40 corruption offsets; here 12 seeded offsets across the file, 32 random bytes each
    size = (data_dir / ULOG).stat().st_size
    at = int(np.random.default_rng(seed).integers(2_000, size - 64))
    p = _damaged(data_dir / ULOG, tmp_path / "c.ulg", at, 32, seed=seed)
    rc = main(["info", str(p), "--json"])
    out, err = capfd.readouterr()
    if rc == 0:
        d = json.loads(out)
        assert d["attitude_samples"] > 0
    else:
        assert rc == 2 and out == "" and err.count("\n") == 1 and "Traceback" not in err


# ---------------------------------------------------------------- no file left open

DJI = "dji/phantom4pro_flight_part1.csv"


def _fds_open_on(path) -> list[str]:
    """This process's descriptors open on ``path`` (an unclosed memory map holds one too)."""
    target = os.path.realpath(path)
    out = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            if os.readlink(f"/proc/self/fd/{fd}") == target:
                out.append(fd)
        except OSError:  # closed since the listing (the listing's own descriptor)
            pass
    return out


def _damage_variants(raw: bytes):
    """(name, bytes): the file itself, cut at several lengths, overwritten with seeded junk
    at several offsets, and a run of zeros."""
    yield "intact", raw
    for n in (11, 20, 40, 100, 1000, len(raw) // 2, len(raw) - 3):
        yield f"cut{n}", raw[:n]
    for at in (0, 9, 200, len(raw) // 3):
        b = bytearray(raw)
        b[at : at + 32] = np.random.default_rng(at).integers(0, 256, 32, dtype=np.uint8).tobytes()
        yield f"junk{at}", bytes(b)
    yield "zeros", raw[:16] + bytes(min(4096, len(raw) - 16)) + raw[16 + 4096 :]


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs Linux /proc")
@pytest.mark.parametrize("src,reader", [(TLOG, None), (ULOG, None), (DJI, None),
                                        ("ardupilot/pilot_0004.bin", "fast"),
                                        ("ardupilot/pilot_0004.bin", "pymavlink"),
                                        ("ardupilot/ac311_nan_first671.log", None)])
def test_loaders_leave_no_file_open_on_damaged_logs(data_dir, tmp_path, src, reader,
                                                    monkeypatch):
    """Whatever the damage (the load succeeds with warnings or fails with LogFormatError),
    the loader has closed the file when it returns: no descriptor on it, and no
    ResourceWarning ("unclosed file") once the garbage is collected. The tlog loader used
    to leave pymavlink's reader open: after a failed index (a 40-byte cut) and after
    every successful read, as pymavlink keeps the last reader referenced; the DataFlash
    loader on the text form left it open when pymavlink's constructor raised (junk at 200)."""
    if reader is not None:  # the DataFlash reader the loader uses (both for .bin)
        monkeypatch.setenv("STEADYAIM_DATAFLASH_READER", reader)
    raw = (data_dir / src).read_bytes()
    outcomes = set()
    for name, data in _damage_variants(raw):
        p = tmp_path / f"{name}{os.path.splitext(src)[1]}"
        p.write_bytes(data)
        gc.collect()  # what earlier tests left unclosed is theirs: collected before recording
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ResourceWarning)
            try:
                load_log(p)
                outcomes.add("loaded")
            except ValueError:  # LogFormatError, or a bad value the loader names
                outcomes.add("refused")
            open_fds = _fds_open_on(p)
            gc.collect()
        leaks = [str(w.message) for w in caught if issubclass(w.category, ResourceWarning)
                 and str(tmp_path) in str(w.message)]  # this test's files only
        assert open_fds == [] and leaks == [], (name, open_fds, leaks)
    assert outcomes == {"loaded", "refused"}  # both paths were taken
