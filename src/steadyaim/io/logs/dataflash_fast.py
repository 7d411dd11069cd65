"""A fast ArduPilot DataFlash record reader: whole message types as numpy columns.

One compiled pass over the bytes finds every record (``0xA3 0x95 type``, lengths from the
log's own ``FMT`` records, bytes that start no known record skipped one at a time as
pymavlink's indexer does); each wanted type's bodies are viewed through a numpy dtype built
from its ``FMT`` format string and scaled as pymavlink scales them, so every value equals
pymavlink's (``tests/test_dataflash_fast.py``). A record running past the end of the file
is not returned; strings come back as bytes (:func:`decode`). See
docs/scaling.md#reading-the-dataflash-logs-fast.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from steadyaim.io.logs._series import LogFormatError

__all__ = ["DataFlashRecords", "FmtInfo", "read_records", "decode"]


HEAD1, HEAD2, FMT_TYPE, FMT_LEN = 0xA3, 0x95, 0x80, 89
#: Skipped bytes in the last this many bytes of a file are end-of-log garbage (pymavlink:
#: "528 bytes has been used consistently"), not reported as corruption.
QUIET_TAIL = 528

# format char -> (numpy dtype, divisor or None); pymavlink's FORMAT_TO_STRUCT
_CHARS = {
    "a": ("(32,)<i2", None), "b": ("i1", None), "B": ("u1", None), "g": ("<f2", None),
    "h": ("<i2", None), "H": ("<u2", None), "i": ("<i4", None), "I": ("<u4", None),
    "f": ("<f4", None), "n": ("S4", None), "N": ("S16", None), "Z": ("S64", None),
    "c": ("<i2", 1 / 0.01), "C": ("<u2", 1 / 0.01), "e": ("<i4", 1 / 0.01),
    "E": ("<u4", 1 / 0.01), "L": ("<i4", 1 / 1.0e-7), "d": ("<f8", None), "M": ("i1", None),
    "q": ("<i8", None), "Q": ("<u8", None),
}


@njit(cache=True)
def _scan(data, fmt_len, quiet_tail):  # pragma: no cover - compiled
    """(offsets, types, end, skipped, stop, bad): every record start, the end of the last
    complete record, the bytes skipped between records, the offset of an undefined message
    type where the scan stopped (-1: none), and for the skipped bytes outside the last
    ``quiet_tail`` bytes of the file, the count and first offset of each (byte, next byte)
    pair (``bad[0, code]``, ``bad[1, code]``, code = 256 * byte + next byte) and in
    ``bad[2, :3]`` their number, first and last offset."""
    n = data.shape[0]
    lengths = np.full(256, -1, dtype=np.int64)
    lengths[0x80] = fmt_len
    offs = np.empty(n // 4 + 1, dtype=np.int64)
    typ = np.empty(n // 4 + 1, dtype=np.uint8)
    bad = np.zeros((3, 65536), dtype=np.int64)
    bad[1, :] = -1
    bad[2, 1] = -1
    k = 0
    ofs = 0
    skipped = 0
    end = 0
    stop = -1
    while ofs + 3 < n:
        if data[ofs] != 0xA3 or data[ofs + 1] != 0x95:
            if n - ofs >= quiet_tail or n < quiet_tail:
                code = np.int64(data[ofs]) * 256 + np.int64(data[ofs + 1])
                bad[0, code] += 1
                if bad[1, code] < 0:
                    bad[1, code] = ofs
                bad[2, 0] += 1
                if bad[2, 1] < 0:
                    bad[2, 1] = ofs
                bad[2, 2] = ofs
            ofs += 1
            skipped += 1
            continue
        t = data[ofs + 2]
        ln = lengths[t]
        if ln == -1:  # a type no FMT defined (yet): pymavlink's indexer stops here
            stop = ofs
            break
        if ln < 3:
            ofs += 1
            skipped += 1
            continue
        if t == 0x80:
            if ofs + 5 > n:
                break
            lengths[data[ofs + 3]] = data[ofs + 4]
        offs[k] = ofs
        typ[k] = t
        k += 1
        if ofs + ln <= n:
            end = ofs + ln
        ofs += ln
    return offs[:k], typ[:k], end, skipped, stop, bad


#: Logs up to this size are scanned by :func:`_scan_py` while numba's kernels are not loaded
#: in the process: loading them (numba's target, and scipy.linalg that it imports) costs a
#: fresh process ~0.5 s, the Python scan ~15 ns a byte of a sound log (0.02 s for the
#: shared 1.4 MB log, `steadyaim info`'s case); beyond, or once loaded, the kernel.
PY_SCAN_MAX_BYTES = 8 * 2**20


def _scan_py(data: np.ndarray, fmt_len, quiet_tail):
    """:func:`_scan` in Python: a record a step, a run of skipped bytes at once (numpy
    counts their pairs); the same outputs (tests/test_dataflash_fast.py holds them equal on
    every shared log and on damaged copies)."""
    raw = data.tobytes()
    n = len(raw)
    lengths = [-1] * 256
    lengths[0x80] = fmt_len
    offs: list[int] = []
    typ: list[int] = []
    spans: list[tuple[int, int]] = []  # [lo, hi) of skipped bytes that count as bad
    tail = n if n < quiet_tail else n - quiet_tail + 1  # bad bytes start before this
    ofs = skipped = end = 0
    stop = -1
    while ofs + 3 < n:
        if raw[ofs] != 0xA3 or raw[ofs + 1] != 0x95:  # skip to the next header
            nxt = raw.find(b"\xa3\x95", ofs + 1)
            to = n - 3 if nxt < 0 or nxt > n - 3 else nxt
            if ofs < tail:
                spans.append((ofs, min(to, tail)))
            skipped += to - ofs
            ofs = to
            continue
        t = raw[ofs + 2]
        ln = lengths[t]
        if ln == -1:  # a type no FMT defined (yet): pymavlink's indexer stops here
            stop = ofs
            break
        if ln < 3:
            ofs += 1
            skipped += 1
            continue
        if t == 0x80:
            if ofs + 5 > n:
                break
            lengths[raw[ofs + 3]] = raw[ofs + 4]
        offs.append(ofs)
        typ.append(t)
        if ofs + ln <= n:
            end = ofs + ln
        ofs += ln
    bad = np.zeros((3, 65536), dtype=np.int64)
    bad[1, :] = -1
    bad[2, 1] = -1
    if spans:
        pos = np.concatenate([np.arange(lo, hi, dtype=np.int64) for lo, hi in spans])
        codes = data[pos].astype(np.int64) * 256 + data[pos + 1]
        bad[0] = np.bincount(codes, minlength=65536)
        seen, first = np.unique(codes, return_index=True)
        bad[1, seen] = pos[first]
        bad[2, :3] = pos.size, pos[0], pos[-1]
    return (np.array(offs, dtype=np.int64), np.array(typ, dtype=np.uint8), end, skipped, stop,
            bad)


def _compiled_loaded() -> bool:
    """Whether this process has loaded (or compiled) the compiled scan already."""
    return bool(_scan.signatures)


def _gather_np(data: np.ndarray, offs: np.ndarray, size: int) -> np.ndarray:
    """:func:`_gather` with numpy indexing."""
    return data[(offs + 3)[:, None] + np.arange(size)]


@njit(cache=True)
def _gather(data, offs, size):  # pragma: no cover - compiled
    """(n, size) bytes: the bodies (after the 3-byte header) of the records at ``offs``."""
    out = np.empty((offs.shape[0], size), dtype=np.uint8)
    for i in range(offs.shape[0]):
        o = offs[i] + 3
        for j in range(size):
            out[i, j] = data[o + j]
    return out


@dataclass(frozen=True)
class FmtInfo:
    """One ``FMT`` record: type number, record length (with the 3-byte header), format
    characters and column names."""

    type: int
    length: int
    name: str
    format: str
    columns: tuple[str, ...]


@dataclass
class DataFlashRecords:
    """The records of some message types of one DataFlash log.

    Attributes
    ----------
    path : str
    data_len : int
        File size, bytes.
    end : int
        Offset just past the last complete record (``< data_len``: trailing bytes,
        e.g. a truncated record).
    skipped : int
        Bytes between records that did not start a known record.
    formats : dict of str -> FmtInfo
        Every format the log defines.
    counts : dict of str -> int
        Complete records of every type in the log.
    messages : dict of str -> dict of str -> ndarray
        For each wanted type present: column name -> values (n,) in file order
        (int64 for integer fields, float64 for float and scaled fields, bytes for
        strings, (n, 32) int16 for ``a`` arrays).
    offsets : dict of str -> ndarray
        File offset of each returned record (to interleave types in file order).
    last_end : int
        Offset just past the last record that *starts* in the file (with the length
        its type's last ``FMT`` gives): ``> data_len`` when the last record is cut.
    after_last : bytes
        The (at most 2) bytes at ``last_end``: ``b"\\xa3\\x95"`` where a record starts
        that the scan did not take (in the file's last 3 bytes).
    stopped_at : tuple of (int, int) or None
        ``(type, offset)`` of a record of a type no ``FMT`` defined, where reading
        stopped (as pymavlink's indexer does); None if it read to the end.
    log_starts : ndarray
        Offsets of the FMT records that begin a log: the one defining FMT itself (every
        log's first record) and any defining again a type an earlier FMT defined (a log
        writes each format once; two logs in one file: the second log's FMTs).
    bad_bytes : dict
        The skipped bytes outside the file's last :data:`QUIET_TAIL` bytes (those
        pymavlink reports as ``bad header``; it is quiet about trailing garbage):
        ``count``, ``first``, ``last`` (offsets) and ``pairs`` {256 * byte + next
        byte: (count, first offset)}.
    """

    path: str
    data_len: int
    end: int
    skipped: int
    formats: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    messages: dict = field(default_factory=dict)
    offsets: dict = field(default_factory=dict)
    last_end: int = 0
    after_last: bytes = b""
    stopped_at: tuple | None = None
    bad_bytes: dict = field(default_factory=dict)
    log_starts: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))


def decode(b: bytes) -> str:
    """A string field as pymavlink returns it: UTF-8 (else Latin-1), cut at the first NUL."""
    try:
        s = b.decode("utf-8")
    except UnicodeDecodeError:
        s = b.decode("ISO-8859-1")
    i = s.find("\0")
    return s if i < 0 else s[:i]


_FMT_DTYPE = np.dtype([("type", "u1"), ("length", "u1"), ("name", "S4"), ("format", "S16"),
                       ("columns", "S64")])


def _fmt_records(data: np.ndarray, offs: np.ndarray, gather=_gather) -> list[FmtInfo]:
    offs = offs[offs + FMT_LEN <= data.shape[0]]
    rec = gather(data, offs, FMT_LEN - 3).view(_FMT_DTYPE).reshape(-1)
    out = []
    for t, ln, name, fmt, cols in zip(rec["type"].tolist(), rec["length"].tolist(),
                                      rec["name"].tolist(), rec["format"].tolist(),
                                      rec["columns"].tolist()):
        c = decode(cols).split(",")
        out.append(FmtInfo(t, ln, decode(name), decode(fmt),
                           tuple(x for x in c if x != "") if c != [""] else ()))
    return out


def _dtype(f: FmtInfo):
    names: list[str] = []
    formats: list[str] = []
    offsets: list[int] = []
    scale: dict[str, float] = {}
    pos = 0
    seen: set[str] = set()
    for i, ch in enumerate(f.format):
        if ch not in _CHARS:
            raise LogFormatError(f"DataFlash format {f.name}: unsupported format char {ch!r}")
        dt, div = _CHARS[ch]
        col = f.columns[i] if i < len(f.columns) else f"_{i}"
        if col in seen:  # duplicate column names: pymavlink keeps the last one
            names[names.index(col)] = f"_dup{i}"
        seen.add(col)
        names.append(col)
        formats.append(dt)
        offsets.append(pos)
        pos += np.dtype(dt).itemsize
        if div is not None:
            scale[col] = div
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": max(pos, 1)}), pos, scale


def _columns(rec: np.ndarray, scale: dict) -> dict:
    out = {}
    for name in rec.dtype.names or ():
        if name.startswith("_dup"):
            continue
        v = rec[name]
        k = v.dtype.kind
        if name in scale:
            out[name] = v.astype(np.float64) / scale[name]
        elif k == "f":
            out[name] = v.astype(np.float64)
        elif k in "iu" and v.ndim == 1:
            out[name] = v.astype(np.int64) if v.dtype != np.uint64 else v.copy()
        else:
            out[name] = v.copy()
    return out


def read_records(path, types=None) -> DataFlashRecords:
    """Read the records of ``types`` (message names; None = all) from a DataFlash ``.bin``.

    Raises
    ------
    LogFormatError
        The file is empty, has no FMT records, or a wanted type's format is unusable.
    FileNotFoundError
    """
    p = os.fspath(path)
    data = np.fromfile(p, dtype=np.uint8)
    if data.size == 0:
        raise LogFormatError(f"{p}: empty file")
    gather = _gather
    if data.size <= PY_SCAN_MAX_BYTES and not _compiled_loaded():  # see PY_SCAN_MAX_BYTES
        offs, typ, end, skipped, stop, bad = _scan_py(data, FMT_LEN, QUIET_TAIL)
        gather = _gather_np
    else:
        offs, typ, end, skipped, stop, bad = _scan(data, FMT_LEN, QUIET_TAIL)
    fo = offs[typ == FMT_TYPE]
    fo = fo[fo + 3 < data.size]
    fmts = _fmt_records(data, fo, gather)
    if not fmts:
        raise LogFormatError(f"{p}: no DataFlash FMT records")
    by_type: dict[int, FmtInfo] = {}
    for f in fmts:
        by_type[f.type] = f  # a later FMT for the same type replaces the earlier one
    out = DataFlashRecords(path=p, data_len=int(data.size), end=int(end), skipped=int(skipped))
    # a log begins with the FMT of FMT; where the previous log's cut last record swallowed
    # that one, its FMTs still define again the types the previous log had defined
    defined = data[fo + 3]
    again = np.ones(fo.shape[0], dtype=bool)
    again[np.unique(defined, return_index=True)[1]] = False
    out.log_starts = fo[(defined == FMT_TYPE) | again]
    out.formats = {f.name: f for f in by_type.values()}
    # complete records only (a record running past the end of the file is not one)
    lens = np.zeros(256, dtype=np.int64)
    for t, f in by_type.items():
        lens[t] = f.length
    lens[FMT_TYPE] = by_type[FMT_TYPE].length if FMT_TYPE in by_type else FMT_LEN
    out.last_end = int((offs + lens[typ]).max()) if offs.size else 0
    out.after_last = data[out.last_end:out.last_end + 2].tobytes()
    out.stopped_at = (int(data[stop + 2]), int(stop)) if stop >= 0 else None
    codes = np.flatnonzero(bad[0])
    out.bad_bytes = {"count": int(bad[2, 0]), "first": int(bad[2, 1]), "last": int(bad[2, 2]),
                     "pairs": dict(zip(codes.tolist(), zip(bad[0, codes].tolist(),
                                                           bad[1, codes].tolist())))}
    lens[FMT_TYPE] = FMT_LEN
    complete = offs + lens[typ] <= data.size
    offs, typ = offs[complete], typ[complete]
    counts = np.bincount(typ, minlength=256)
    out.counts = {f.name: int(counts[t]) for t, f in by_type.items() if counts[t]}
    wanted = set(out.formats) if types is None else set(types)
    for t, f in by_type.items():
        if f.name not in wanted or not counts[t]:
            continue
        dt, size, scale = _dtype(f)
        if size != f.length - 3:
            raise LogFormatError(
                f"{p}: DataFlash format {f.name}: {f.format!r} is {size} bytes, the FMT "
                f"says {f.length - 3}")
        o = offs[typ == t]
        rec = gather(data, o, size).view(dt).reshape(-1)
        out.messages[f.name] = _columns(rec, scale)
        out.offsets[f.name] = o
    return out
