"""ArduPilot DataFlash log reader, binary ``.bin`` and text ``.log``: :func:`read_dataflash`
returns the needed message types as arrays, :func:`~steadyaim.io.logs._assemble.assemble`
makes the ``FlightLog``.

Two record readers, one result (``reader=``, else ``$STEADYAIM_DATAFLASH_READER``, else
``"auto"``): ``"fast"`` (:func:`steadyaim.io.logs.dataflash_fast.read_records`, binary
only), ``"pymavlink"`` (its ``DFReader``, either form) and ``"auto"`` (the fast reader for a
binary log; pymavlink for the text form and a binary log the fast reader refuses or fails
on). See docs/scaling.md#reading-the-dataflash-logs-fast for the two readers, and
docs/replay.md#what-is-read-from-each-format for what is read from which message: the
time base per FMT definition, boot sessions placed by GPS time, the active estimator's
primary core and the trim, the damage warnings.
"""

from __future__ import annotations

import functools
import os
import re
from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np

from steadyaim.conventions import C_RFU_FROM_FRD, DEFAULT_SEQUENCE
from steadyaim.geometry.rotations import (
    attitude_from_quat,
    attitude_matrix,
    euler_from_matrix,
)
from steadyaim.io.logs._assemble import (
    READERS,
    LogRecords,
    boot_sessions,
    construct_closing,
    group_printed,
    place_sessions,
    read_log,
    reader_choice,
    shift_times,
    unexplained_drops,
)
from steadyaim.io.logs._series import FlightLog, LogFormatError

__all__ = ["load_dataflash", "read_dataflash", "READERS", "READER_ENV", "REPLAY_TYPES"]

#: The message types the replay reads (either reader).
REPLAY_TYPES = (
    "ATT", "XKQ", "XKQ1", "XKQ2", "XKQ3", "NKQ", "NKQ1", "NKQ2", "XKF4", "NKF4",
    "GPS", "IMU", "POS", "MNT", "PARM", "VER", "MSG",
)
_TYPES = list(REPLAY_TYPES)
#: how a MSG record that names the firmware starts
_FIRMWARES = ("ArduCopter", "ArduPlane", "ArduRover", "ArduSub", "Rover")
_GPS_EPOCH_WEEK_S = 604800.0
#: Environment variable giving the default ``reader`` (e.g. ``pymavlink`` to compare).
READER_ENV = "STEADYAIM_DATAFLASH_READER"


def _time_getter(fmt):
    """How to read a message type's boot time from its FMT columns: (field, scale) or None."""
    cols = fmt.columns
    if "TimeUS" in cols:
        return "TimeUS", 1e-6
    if fmt.name.startswith("GPS"):
        # 3.1/3.2: boot time in T, TimeMS is the GPS time of week; 3.0: only GPS "Time"
        return ("T", 1e-3) if "T" in cols else None
    if "TimeMS" in cols:
        return "TimeMS", 1e-3
    return None


def _gps_time(msg) -> float:
    """GPS time of a GPS record (s since the GPS epoch), NaN if it has none."""
    for wk, ms in (("GWk", "GMS"), ("Week", "TimeMS")):
        w, t = getattr(msg, wk, None), getattr(msg, ms, None)
        if w is not None and t is not None and w > 0:
            return w * _GPS_EPOCH_WEEK_S + t / 1e3
    return float("nan")


def _gps_times(cols: dict, n: int) -> np.ndarray:
    """:func:`_gps_time` of every record of a GPS column dict, with the same arithmetic."""
    out = np.full(n, np.nan)
    for wk, ms in (("Week", "TimeMS"), ("GWk", "GMS")):  # the first pair found wins: last here
        if wk in cols and ms in cols:
            w, t = cols[wk], cols[ms]
            ok = w > 0
            out[ok] = w[ok].astype(np.float64) * _GPS_EPOCH_WEEK_S + t[ok].astype(np.float64) / 1e3
    return out


def _damage_words(end: int, data_len: int, head: bytes) -> list[str]:
    """Truncation / unread tail of a binary log: ``end`` is just past the last record that
    starts in the file, ``head`` the two bytes there."""
    rest = data_len - end
    if end > data_len:
        return [
            f"log truncated: the last record runs {end - data_len} byte(s) past the end of "
            f"the file ({data_len} bytes); it is ignored"
        ]
    if 0 < rest < 3 or (rest >= 3 and head == b"\xa3\x95" and rest < 512):
        return [
            f"log ends mid-record: {rest} byte(s) after the last complete record "
            "(truncated file); the partial record is ignored"
        ]
    if rest >= 528:
        return [
            f"corrupted log: the last {rest} byte(s) (from offset {end}) could not be read as "
            "DataFlash records and are ignored"
        ]
    return []


def _damage_binary(m) -> list[str]:
    """:func:`_damage_words` from pymavlink's index of record offsets."""
    end = 0
    for tnum, offs in enumerate(m.offsets):
        if offs and tnum in m.formats:
            end = max(end, offs[-1] + m.formats[tnum].len)
    return _damage_words(end, m.data_len, bytes(m.data_map[end : end + 2]))


def _summary_words(n_bad: int, lo: int, hi: int, skipped: list[str], unknown: str | None):
    out = []
    if n_bad:
        out.append(
            f"corrupted log: {n_bad} byte(s) that do not start a DataFlash record skipped "
            f"between offsets {lo} and {hi}"
        )
    if skipped:
        n = sum(int(s.split()[1]) for s in skipped if s.split()[1].isdigit())
        out.append(
            f"corrupted log: {n} bad byte(s) skipped while reading ({len(skipped)} place(s))"
        )
    if unknown:
        out.append(
            f"corrupted log: {unknown}; reading stops there, the rest of the file is lost"
        )
    return out


def summarize_pymavlink(lines: list[str]) -> list[str]:
    """What pymavlink's prints (``bad header``, ``Skipped N bad bytes``, ``unknown msg
    type``) say about the file, as warnings (the lines themselves are added too)."""
    bad = [int(m.group(1)) for ln in lines if (m := re.search(r"bad header .* at (\d+)", ln))]
    unk = [ln for ln in lines if "unknown msg type" in ln]
    return _summary_words(len(bad), min(bad, default=0), max(bad, default=0),
                          [ln for ln in lines if ln.startswith("Skipped ")],
                          unk[0] if unk else None)


def _fast_printed_words(r, limit: int = 20) -> list[str]:
    """The warnings a pymavlink read of the same file gets from its prints
    (:func:`summarize_pymavlink`, then ``read_log``'s grouping of the printed lines), from
    what the fast reader counted: pymavlink's indexer prints ``bad header 0x<byte><next
    byte> at <offset>`` for each skipped byte outside the last 528 bytes, and ``unknown
    msg type`` where it stops."""
    from steadyaim.io.logs.dataflash_fast import QUIET_TAIL

    bb = r.bad_bytes
    unk = None
    if r.stopped_at is not None:
        t, ofs = r.stopped_at
        if r.data_len - ofs >= QUIET_TAIL or r.data_len < QUIET_TAIL:
            unk = f"unknown msg type 0x{t:02x} ({t}) at {ofs}"
    out = _summary_words(bb.get("count", 0), bb.get("first", 0), bb.get("last", 0), [], unk)
    pairs = sorted(bb.get("pairs", {}).items(), key=lambda kv: kv[1][1])  # by first offset
    lines = [f"bad header 0x{code:04x} at {first}" for code, (_, first) in pairs]
    counts = [count for _, (count, _) in pairs]
    if unk:
        lines, counts = lines + [unk], counts + [1]
    return out + group_printed(lines, "parser", limit, counts)


@dataclass
class _Collected:
    """The needed records of one log, as either record reader collects them.

    ``rec``: name -> (n, 2 + k) float64 rows ``seq, boot s (NaN: untimed), payload...``,
    ``seq`` the record's rank among the needed types in file order (1, 2, ...);
    ``quat``: (family, core) -> rows ``seq, boot, Q1..Q4``; ``seq_boot``: (m, 4) rows
    ``seq, boot, GPS time, log start`` of every timed record (log start 1: a new log's
    header lies between the previous timed record and this one, see
    :attr:`~steadyaim.io.logs.dataflash_fast.DataFlashRecords.log_starts`); the Counters in
    order of first appearance.
    """

    rec: dict
    seq_boot: np.ndarray
    quat: dict
    primary: Counter
    aekf: Counter
    params: dict
    meta: dict
    getters: dict
    untimed: set
    warns: list
    printed: list = field(default_factory=list)


def _first_counter(items) -> Counter:
    """Counter of ``(first offset, key, count)`` items, keys inserted in order of first
    appearance (ties of ``most_common`` go to the key seen first, as counting record by
    record does)."""
    c: Counter = Counter()
    for _, key, n in sorted(items, key=lambda x: x[0]):
        c[key] += n
    return c


def _by_value(offsets: np.ndarray, values: np.ndarray) -> list:
    """``(first offset, value, count)`` of each distinct value."""
    u, first, cnt = np.unique(values, return_index=True, return_counts=True)
    return [(int(offsets[f]), int(v), int(c)) for v, f, c in zip(u, first, cnt)]


def _collect_fast(p: str, progress) -> _Collected:
    """The needed records through :func:`~steadyaim.io.logs.dataflash_fast.read_records`:
    whole message types as numpy columns, then the rows of :func:`_from_columns`."""
    from steadyaim.io.logs.dataflash_fast import decode, read_records

    if progress:
        progress(0, 100)
    r = read_records(p, _TYPES)
    if progress:
        progress(70, 100)
    warns = _damage_words(r.last_end, r.data_len, r.after_last)
    return _from_columns(r.messages, r.offsets, r.formats, decode, warns,
                         {"dataflash_form": "binary"}, _fast_printed_words(r),
                         r.log_starts)


def _from_columns(msgs: dict, offsets: dict, formats: dict, to_str, warns: list, meta: dict,
                  printed: list, log_starts: np.ndarray) -> _Collected:
    """The rows of :class:`_Collected` from whole message types as columns, the one home of
    what is taken from each type (both readers come here).

    ``msgs``: type -> {field: (n,) array}, string fields as ``to_str(value)`` reads them;
    ``offsets``: type -> (n,) file order of its records (any increasing key: byte offsets,
    ranks); ``formats``: type -> its FMT (``.name``, ``.columns``); ``log_starts``: where
    log headers lie, on the same key."""
    present = [t for t in _TYPES if t in msgs]
    # seq: each record's rank among the needed types in file order, as the loop counts it
    seq: dict[str, np.ndarray] = {}
    if present:
        allo = np.concatenate([offsets[t] for t in present])
        rank = np.empty(allo.shape[0], dtype=np.float64)
        rank[np.argsort(allo, kind="stable")] = np.arange(1, allo.shape[0] + 1)
        k = 0
        for t in present:
            seq[t] = rank[k : k + offsets[t].shape[0]]
            k += offsets[t].shape[0]
    getters: dict[str, object] = {}
    untimed: set[str] = set()
    boot: dict[str, np.ndarray] = {}
    sb_parts = []
    for t in present:
        cols, n = msgs[t], seq[t].shape[0]
        g = getters[t] = _time_getter(formats[t])
        if g is None:
            boot[t] = np.full(n, np.nan)
            if t not in ("PARM", "VER", "MSG"):
                untimed.add(t)
            continue
        boot[t] = cols[g[0]].astype(np.float64) * g[1]
        gt = _gps_times(cols, n) if t == "GPS" else np.full(n, np.nan)
        sb_parts.append(np.column_stack([seq[t], boot[t], gt, offsets[t]]))
    sb = np.concatenate(sb_parts) if sb_parts else np.empty((0, 4))
    sb = sb[np.argsort(sb[:, 0], kind="stable")]
    # a log header between the previous timed record and this one
    starts = np.searchsorted(np.sort(log_starts), sb[:, 3])
    sb[:, 3] = np.diff(starts, prepend=0) > 0

    def rows(t: str, sel, names) -> np.ndarray:
        """``seq, boot, fields...`` rows of type ``t`` (a None field: NaN), ``sel`` of them."""
        cols = msgs[t]
        a = np.column_stack([seq[t], boot[t]] + [
            cols[c].astype(np.float64) if c is not None else np.full(seq[t].shape, np.nan)
            for c in names
        ])
        return a if sel is None else a[sel]

    def inst(t: str, name: str = "I") -> np.ndarray:
        c = msgs[t].get(name)
        return np.zeros(seq[t].shape[0], dtype=np.int64) if c is None else c.astype(np.int64)

    rec: dict[str, np.ndarray] = {}
    quat_parts: dict[tuple[str, int], list] = defaultdict(list)
    aekf: Counter = Counter()
    prim_items: list = []
    qcols = ("Q1", "Q2", "Q3", "Q4")
    for t in present:
        cols = msgs[t]
        if t == "ATT":
            rec["ATT"] = rows(t, None, ("Roll", "Pitch", "Yaw"))
            if "AEKF" in cols:
                aekf = _first_counter(_by_value(offsets[t], inst(t, "AEKF")))
        elif t in ("XKQ", "NKQ"):
            core = inst(t, "C")
            for c in np.unique(core).tolist():
                quat_parts[(t, c)].append(rows(t, core == c, qcols))
        elif t[:3] in ("XKQ", "NKQ"):
            quat_parts[(t[:3], int(t[3]) - 1)].append(rows(t, None, qcols))
        elif t in ("XKF4", "NKF4"):
            if "PI" in cols:
                pis = _by_value(offsets[t], inst(t, "PI"))
                prim_items += [(o, (t[0], v), n) for o, v, n in pis]
        elif t == "GPS":
            rec["GPS"] = rows(t, inst(t) == 0, ("Lat", "Lng", "Alt", "Status", "NSats"))
        elif t == "IMU":
            rec["IMU"] = rows(t, inst(t) == 0, ("GyrX", "GyrY", "GyrZ"))
        elif t == "POS":
            rec["POS"] = rows(t, None, ("Lat", "Lng", "Alt"))
        elif t == "MNT":
            mi = inst(t)
            if "YawE" in cols or "YawB" in cols:
                names: tuple = ("Roll", "Pitch", "YawE" if "YawE" in cols else None,
                                "YawB" if "YawB" in cols else None)
                key = "MNT"
            elif "MY" in cols:
                names, key = ("MR", "MP", "MY", None), "MNTu"
            else:
                continue
            for i in np.unique(mi).tolist():
                rec[f"{key}{i}"] = rows(t, mi == i, names)
    rec = {k: v for k, v in rec.items() if v.shape[0]}
    quat = {}
    for qk, parts in quat_parts.items():
        a = np.concatenate(parts)
        quat[qk] = a[np.argsort(a[:, 0], kind="stable")]
    params: dict[str, float] = {}
    if "PARM" in msgs:
        for name, value in zip(msgs["PARM"]["Name"].tolist(), msgs["PARM"]["Value"].tolist()):
            params[to_str(name)] = float(value)
    # VER and MSG in file order: VER's FWS wins, else the first MSG naming the firmware
    texts = []
    for t, name in (("VER", "FWS"), ("MSG", "Message")):
        if t in msgs:
            vals = msgs[t][name].tolist() if name in msgs[t] else [b""] * seq[t].shape[0]
            texts += [(o, t, v) for o, v in zip(offsets[t].tolist(), vals)]
    for _, t, v in sorted(texts, key=lambda x: x[0]):
        if t == "VER":
            meta["firmware"] = to_str(v) or meta.get("firmware", "")
        elif "firmware" not in meta:
            txt = to_str(v)
            if txt.startswith(_FIRMWARES):
                meta["firmware"] = txt
    return _Collected(
        rec=rec, seq_boot=sb, quat=quat, primary=_first_counter(prim_items), aekf=aekf,
        params=params, meta=meta, getters=getters, untimed=untimed, warns=warns,
        printed=printed,
    )


def read_dataflash(path, *, progress=None, reader=None) -> LogRecords:
    """Record reader: the needed DataFlash messages of ``path`` (binary or text) as arrays.

    Parameters
    ----------
    path : str or path-like
    progress : callable(done, total) or None
        Percent done (``total`` 100).
    reader : {"auto", "fast", "pymavlink"} or None
        Which record reader (module doc); None: ``$STEADYAIM_DATAFLASH_READER``, else
        ``"auto"``. With ``"pymavlink"`` its prints about skipped bytes go to stderr and
        become warnings in :func:`load_dataflash`; the fast reader puts the same
        warnings in the returned records.

    Raises
    ------
    LogFormatError
        No attitude, no boot clock; with ``reader="fast"``: a text log, or a binary one
        the fast reader cannot read.
    ValueError
        An unknown ``reader``.
    """
    p = os.fspath(path)
    how = reader_choice(reader, READER_ENV, "DataFlash")
    with open(p, "rb") as f:
        text = f.read(2) != b"\xa3\x95"
    col = None
    if how == "fast" and text:
        raise LogFormatError(
            f"{p}: the fast DataFlash reader reads binary logs only (this one is text); "
            "use reader='auto' or 'pymavlink'"
        )
    failed = None
    if how != "pymavlink" and not text:
        try:
            col = _collect_fast(p, progress)
        except (LogFormatError, KeyError) as e:  # refused: pymavlink reads it (auto)
            if how == "fast":
                if isinstance(e, KeyError):
                    raise LogFormatError(f"{p}: a needed DataFlash field is missing: {e}") from None
                raise
        except Exception as e:  # a failure of the fast reader itself: say so, read it anyway
            if how == "fast":
                raise
            failed = f"{type(e).__name__}: {e}"
    if col is None:
        col = _collect_pymavlink(p, text, progress)
        if failed:
            col.warns.append(f"the fast DataFlash reader failed ({failed}); read with pymavlink")
    out = _finish(p, col)
    out.warnings.extend(col.printed)
    return out


def _without_clock(cls):
    """``cls`` (a pymavlink ``DFReader``) without its clock: every record here is timed by
    its own ``TimeUS``/``TimeMS`` field (:func:`_time_getter`), never by the
    ``_timestamp`` pymavlink's clock gives it. ``init_clock`` reads the log from the start
    to find a time base and the clock then stamps every message; skipped, the messages and
    their fields are the same (``tests/test_logs.py``: both readers equal) at about the
    cost of a bare ``recv_match`` loop (``benchmarks/bench_logread.py``)."""

    def init_clock(self):
        self.clock = None

    return type(cls.__name__, (cls,), {"init_clock": init_clock})


def _collect_pymavlink(p: str, text: bool, progress) -> _Collected:
    """The needed records through pymavlink's ``DFReader`` (``recv_match``), gathered per
    message type and turned into columns as pymavlink's field getter turns each value
    (:func:`_pymavlink_columns`), then the rows of :func:`_from_columns`."""
    from pymavlink import DFReader

    cb = (lambda pct: progress(round(0.3 * pct), 100)) if progress else None
    m = construct_closing(_without_clock(DFReader.DFReader_text if text
                                         else DFReader.DFReader_binary), p,
                          zero_time_base=False, progress_callback=cb)
    with m:  # closes the file (else a ResourceWarning turns up in a later load)
        warns: list[str] = [] if text else _damage_binary(m)
        if text:
            with open(p, "rb") as fh:
                fh.seek(max(m.data_len - 1, 0))
                ends_nl = fh.read(1) in (b"\n", b"")
            if not ends_nl:
                warns.append(
                    "text log ends mid-line (truncated file); the partial last line is ignored"
                )
        # per type: the FMT of each record (a type may be redefined) and its raw elements;
        # the records of the text types (PARM, VER, MSG: few) themselves, for their strings
        got: dict[str, list] = defaultdict(list)
        seqs: dict[str, list] = defaultdict(list)
        seq = 0
        log_starts: list[float] = []  # where a log header lies between two records (seq)
        fmt_types: set = set()  # the types FMT records defined so far
        wanted = set(_TYPES) | {"FMT"}
        listed = list(wanted)
        nxt = _indexed_next(m, wanted) if not text else (lambda: m.recv_match(type=listed))
        while True:
            try:
                msg = nxt()
            except Exception as e:  # a corrupt record in the middle
                warns.append(f"parse stopped at offset {m.offset}: {type(e).__name__}: {e}")
                break
            if msg is None:
                break
            if msg.fmt.name not in wanted:  # damage: another type parsed at an indexed offset
                continue
            if text and m.offset > m.data_len and warns and "mid-line" in warns[-1]:
                break  # the partial last line of a truncated text log
            if msg.fmt.name == "FMT":  # a log header: FMT of FMT, or a format defined again
                ft = getattr(msg, "Type", None)
                if ft == 0x80 or ft in fmt_types:
                    log_starts.append(seq + 0.5)
                fmt_types.add(ft)
                continue
            seq += 1
            if progress and seq % 4096 == 0:
                progress(30 + round(70 * m.offset / max(m.data_len, 1)), 100)
            typ = msg.fmt.name
            got[typ].append(msg if typ in _TEXT_TYPES else (msg.fmt, msg._elements))
            seqs[typ].append(seq)
    msgs, formats = {}, {}
    for typ, items in got.items():
        msgs[typ], formats[typ] = _pymavlink_columns(typ, items, apply_multiplier=not text)
    offsets = {t: np.asarray(v, dtype=np.float64) for t, v in seqs.items()}
    return _from_columns(msgs, offsets, formats, str, warns,
                         {"dataflash_form": "text" if text else "binary"}, [],
                         np.asarray(log_starts, dtype=np.float64))


def _indexed_next(m, types: set):
    """The next record of ``types`` of a binary ``DFReader`` ``m`` at each offset its own
    index (``offsets``/``counts``, built when it opened the log) holds for them, in file
    order, parsed by its ``_parse_next`` — the records ``recv_match(type=types)`` returns,
    without its per-call scan over the types' index positions (~17 % of the loader's time on
    a 3.4 MB log); None at the end."""
    ids = [m.name_to_id[t] for t in types if t in m.name_to_id]
    parts = [np.asarray(m.offsets[i][: m.counts[i]], dtype=np.int64) for i in ids]
    offs = np.sort(np.concatenate(parts)) if parts else np.empty(0, dtype=np.int64)
    it = iter(offs.tolist())

    def nxt():
        for off in it:  # every indexed offset, as recv_match visits them (also after damage)
            m.offset = off
            m.remaining = m.data_len - off
            return m._parse_next()
        return None

    return nxt


#: the types whose string fields are read (through pymavlink's own field getter)
_TEXT_TYPES = frozenset({"PARM", "VER", "MSG"})
#: the numeric fields :func:`_from_columns` reads of any type (times, instances, values)
_FIELDS = frozenset({
    "TimeUS", "TimeMS", "T", "I", "C", "PI", "AEKF", "Roll", "Pitch", "Yaw",
    "Q1", "Q2", "Q3", "Q4", "Lat", "Lng", "Alt", "Status", "NSats", "GWk", "GMS", "Week",
    "GyrX", "GyrY", "GyrZ", "YawE", "YawB", "MR", "MP", "MY",
})


def _pymavlink_columns(typ: str, items: list, *, apply_multiplier: bool):
    """``({field: (n,) array}, FMT)`` of one type's records as pymavlink returns each value.

    ``items``: the records themselves (:data:`_TEXT_TYPES`: every field through
    ``DFMessage.__getattr__``) or ``(FMT, elements)`` pairs, whose numeric fields of
    :data:`_FIELDS` get the getter's arithmetic here, per column: the FMT's conversion
    (``float``/``int``; elements of a binary log already are those numbers, a text log's
    are strings), then its multiplier — divided by ``1/m`` for ``0 < m < 1``, else
    multiplied — where the reader applies multipliers (binary logs). A field missing
    from a record's FMT (a redefined type) is NaN. The FMT returned is the last record's."""
    if typ in _TEXT_TYPES:
        fmt = items[-1].fmt
        names = list(dict.fromkeys(c for msg in items for c in msg.fmt.columns))
        return {c: np.array([getattr(msg, c, float("nan")) for msg in items], dtype=object)
                for c in names}, fmt
    fmt = items[-1][0]
    groups: dict[int, list] = {}  # records of each FMT object, in order
    for k, (f, _) in enumerate(items):
        groups.setdefault(id(f), [f, []])[1].append(k)
    names = [c for c in dict.fromkeys(c for f, _ in groups.values() for c in f.columns)
             if c in _FIELDS]
    out: dict[str, np.ndarray] = {}
    # each FMT group's elements transposed once: a tuple per field
    fields = {g: list(zip(*(items[k][1] for k in rows))) for g, (_, rows) in groups.items()}
    for c in names:
        col = np.full(len(items), np.nan)
        for g, (f, rows) in groups.items():
            i = f.colhash.get(c)
            if i is None or i >= len(fields[g]):
                continue
            conv, mult = f.msg_types[i], f.msg_mults[i]
            if conv not in (float, int):
                raise KeyError(f"{typ}.{c} is not a number")
            v = fields[g][i]
            a = np.array(v if apply_multiplier else [conv(x) for x in v], dtype=np.float64)
            if mult is not None and apply_multiplier:
                a = a / (1 / mult) if 0.0 < mult < 1.0 else a * mult
            col[rows] = a
        out[c] = col
    return out, fmt


def _finish(p: str, col: _Collected) -> LogRecords:
    """Time base, sessions, attitude choice and streams of the collected records."""
    # -- time base: untimed records by record order between timed ones; boot sessions
    rec, quat, params, meta, warns = col.rec, col.quat, col.params, col.meta, col.warns
    if "ATT" not in rec and not quat:
        raise LogFormatError(f"{p}: DataFlash log has no attitude (ATT/XKQ/NKQ) records")
    sb = col.seq_boot
    if sb.shape[0] == 0:
        raise LogFormatError(
            f"{p}: no record of this DataFlash log has a boot-clock time field (TimeUS, "
            "TimeMS, GPS.T: ArduCopter 3.0-era format): the attitude cannot be time-aligned "
            "with the GPS fixes; not supported"
        )
    sess_all = boot_sessions(sb[:, 1], restart=sb[:, 3] > 0)
    jumps = unexplained_drops(sb[:, 1], sess_all)
    if jumps:
        warns.append(
            f"damaged time stamps: {jumps} implausible jump(s) of the boot clock (it falls "
            "back and stays there with no new log header: corrupted time fields, not a "
            "reboot); the records out of order are dropped, not made a boot session")
    sessions = place_sessions(sess_all, sb[:, 1], sb[:, 2])
    tl_all = shift_times(sb[:, 1], sess_all, sessions)
    if col.untimed:
        warns.append(
            f"{', '.join(sorted(col.untimed))} record(s) have no time field (ArduCopter 3.0/3.1 "
            "format): their times are interpolated by record order between the log's timed "
            "records"
        )

    def on_timeline(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(timeline time, session, payload columns) of rows whose first two columns are seq,
        boot."""
        sq, boot = a[:, 0], a[:, 1]
        t = np.interp(sq, sb[:, 0], tl_all)
        s = sess_all[np.clip(np.searchsorted(sb[:, 0], sq, side="right") - 1, 0, None)]
        timed = np.isfinite(boot)
        if timed.any():
            t[timed] = shift_times(boot[timed], s[timed], sessions)
        return t, s, a[:, 2:]

    # -- which attitude
    active = col.aekf.most_common(1)[0][0] if col.aekf else None
    fam = {3: "XKQ", 2: "NKQ"}.get(active) if active is not None else None
    if fam is None and active is None:
        fam = "XKQ" if any(k[0] == "XKQ" for k in quat) else ("NKQ" if quat else None)
    cores = sorted(c for (f, c) in quat if f == fam) if fam else []
    source = ""
    t = C = s_att = None
    if cores:
        assert fam is not None
        pri = [c for (f, c), _ in col.primary.most_common() if f == fam[0]]
        par = params.get("EK3_PRIMARY" if fam == "XKQ" else "EK2_PRIMARY")
        core = pri[0] if pri else (int(par) if par is not None else 0)
        if core not in cores:
            core = cores[0]
        tq, sq_, q = on_timeline(quat[(fam, core)])
        ident = (q[:, 0] == 1.0) & (q[:, 1] == 0) & (q[:, 2] == 0) & (q[:, 3] == 0)
        if ident.any():
            warns.append(
                f"attitude: {int(ident.sum())} identity {fam} quaternion(s) dropped "
                "(EKF not initialised)"
            )
        if (~ident).any():
            t, s_att, q = tq[~ident], sq_[~ident], q[~ident]
            tx, ty = params.get("AHRS_TRIM_X", 0.0), params.get("AHRS_TRIM_Y", 0.0)
            C = attitude_from_quat(q, order="wxyz")
            if tx or ty:
                # ArduPilot reports ATT = EKF Euler angles minus the trim (roll, pitch)
                y, pt, r = euler_from_matrix(C, sequence=DEFAULT_SEQUENCE)
                C = attitude_matrix(y, pt - ty, r - tx, sequence="ned-zyx")
            source = f"{fam} core {core} (q_ned_from_frd, wxyz)" + (
                f" with AHRS_TRIM_X={tx:.5f}, AHRS_TRIM_Y={ty:.5f} rad" if tx or ty else ""
            )
    if t is None:
        if "ATT" not in rec:
            raise LogFormatError(f"{p}: DataFlash log has no usable attitude records")
        t, s_att, a = on_timeline(rec["ATT"])
        C = attitude_matrix(a[:, 2], a[:, 1], a[:, 0], sequence="ned-zyx", degrees=True)
        why = (
            "ATT.AEKF=0: DCM was the active attitude estimator"
            if active == 0
            else "no EKF quaternion"
        )
        source = f"ATT Roll/Pitch/Yaw (degrees, aerospace ZYX); {why}"
        if active == 0 and quat:
            warns.append(
                "attitude from ATT, not XKQ: the log says DCM (AEKF=0) was the active estimator"
            )

    gps_raw = None
    if "GPS" in rec:
        tg, _, g = on_timeline(rec["GPS"])
        gps_raw = dict(
            time=tg, lat_deg=g[:, 0], lon_deg=g[:, 1], alt_m=g[:, 2],
            fix_type=g[:, 3].astype(int), n_sats=g[:, 4].astype(int), source="GPS[0]",
        )
        if col.getters.get("GPS") and col.getters["GPS"][0] == "T":  # type: ignore[index]
            meta["gps_time_base"] = "GPS.T (boot ms); GPS.TimeMS is GPS time of week"
    fused = None
    if "POS" in rec:
        tp, _, fp = on_timeline(rec["POS"])
        fused = dict(time=tp, lat_deg=fp[:, 0], lon_deg=fp[:, 1], alt_m=fp[:, 2], source="POS")
    gyro_raw = None
    if "IMU" in rec:
        tw, _, w = on_timeline(rec["IMU"])
        gyro_raw = dict(time=tw, rates_body=w @ C_RFU_FROM_FRD.T, source="IMU[0] GyrX/Y/Z")
    gimbals = []
    for key in sorted(k for k in rec if k.startswith("MNT")):
        tm, _, a = on_timeline(rec[key])
        inst = key.lstrip("MNTu")
        # the older MR/MP/MY form: frame unknown; else YawE (earth) if logged, else YawB (body)
        old = key.startswith("MNTu")
        earth = not old and np.isfinite(a[:, 2]).all()
        fields = "MR/MP/MY" if old else f"Roll/Pitch/{'YawE' if earth else 'YawB'}"
        gimbals.append(dict(
            time=tm, roll=np.deg2rad(a[:, 0]), pitch=np.deg2rad(a[:, 1]),
            yaw=np.deg2rad(a[:, 2] if old or earth else a[:, 3]),
            frame="unknown" if old else ("earth" if earth else "body"),
            device=f"MNT[{inst}]", source=f"MNT[{inst}] {fields} (deg)",
        ))
    meta["params"] = {
        k: params[k]
        for k in ("AHRS_TRIM_X", "AHRS_TRIM_Y", "AHRS_EKF_TYPE", "AHRS_ORIENTATION", "EK3_PRIMARY")
        if k in params
    }
    if active is not None:
        meta["active_estimator"] = {0: "DCM", 2: "EKF2", 3: "EKF3", 10: "SIM", 11: "external"}.get(
            active, str(active)
        )
    assert t is not None and C is not None
    return LogRecords(
        path=p,
        fmt="dataflash",
        att_time=t,
        C_body_from_geo=C,
        attitude_source=source,
        att_session=s_att,
        sessions=sessions,
        gps=gps_raw,
        fused=fused,
        gyro=gyro_raw,
        gimbals=gimbals,
        warnings=warns,
        meta=meta,
    )


def load_dataflash(path, *, progress=None, reader=None) -> FlightLog:
    """ArduPilot DataFlash ``.bin`` or text ``.log`` -> :class:`FlightLog` (``progress`` as in
    :func:`~steadyaim.io.logs.load_log`; ``reader`` as in :func:`read_dataflash`, the
    result is the same).

    Examples
    --------
    Where the DCM estimator was active the attitude is the log's own ``ATT`` record,
    as pymavlink reads it:

    >>> from pathlib import Path
    >>> import numpy as np
    >>> import steadyaim as sa
    >>> data = Path(sa.__file__).parents[2] / "tests" / "data"  # in a source checkout
    >>> from pymavlink import DFReader
    >>> p = data / "ardupilot" / "pilot_0004.bin"
    >>> log = sa.load_dataflash(p)
    >>> m = DFReader.DFReader_binary(str(p))
    >>> att = []
    >>> while (msg := m.recv_match(type="ATT")) is not None:
    ...     att.append(msg.Pitch)
    >>> log.attitude_source.startswith("ATT")
    True
    >>> bool(np.allclose(np.degrees(log.pitch), att, atol=1e-4))
    True
    """
    # an unknown reader is the caller's error, not a damaged log
    reader_choice(reader, READER_ENV, "DataFlash")
    return read_log(
        path, "DataFlash log", functools.partial(read_dataflash, reader=reader),
        progress=progress, summarize=summarize_pymavlink,
    )
