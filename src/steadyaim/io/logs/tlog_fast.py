"""A fast MAVLink telemetry log (``.tlog``) reader: whole message types as numpy columns.

One compiled pass does what pymavlink's ``mavmmaplog`` + ``recv_match(type=...)`` does
(the tlog stage's other reader), byte for byte: its index walk (a record start where the
byte after the 8-byte big-endian µs stamp is ``0xFE`` / ``0xFD``, skipped by the length
its header gives, other bytes one at a time), then for every indexed record of a read
type a seek there and its parser — the stamp (a scan forward for a stamp within 3 days of
the last good one after bad data), the frame by its length, the CRC over header + payload
+ the dialect's CRC extra, the signature block skipped, bad frames and runs of non-marker
bytes as its ``BAD_DATA`` — and after the last indexed record its sequential reading to
the end. Each wanted type's payloads (MAVLink 2 truncated ones zero-extended) are viewed
through a numpy dtype built from pymavlink's own struct format, so every value is
pymavlink's (``tests/test_tlog_fast.py``). Messages are decoded with the MAVLink 2 module of
pymavlink's dialect (pymavlink switches to it on a MAVLink 2 stream; on a stream that starts
with MAVLink 1 it stays on the MAVLink 1 module, which lacks the message ids above 255).
"""

from __future__ import annotations

import functools
import os
import re
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from steadyaim.io.logs._series import LogFormatError

__all__ = ["TlogRecords", "read_records", "walk"]

_FE, _FD = 0xFE, 0xFD
_NONE, _MSG, _BAD, _UNKNOWN = 0, 1, 2, 3
_NIDS = 1 << 16  # every id of pymavlink's dialects is below this
_3_DAYS = 3 * 24 * 60 * 60


@njit(cache=True)
def _crc(buf, start, stop, extra):  # pragma: no cover - compiled
    """X.25 CRC of ``buf[start:stop]`` then ``extra`` (pymavlink's ``x25crc``)."""
    crc = 0xFFFF
    for i in range(start, stop + 1):
        b = buf[i] if i < stop else extra
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(cache=True)
def _stamp(data, pos):  # pragma: no cover - compiled
    v = np.uint64(0)
    for j in range(8):
        v = (v << np.uint64(8)) | np.uint64(data[pos + j])
    return v


# state slots: st (int64) and ft (float64)
_POS, _BIDX, _BLEN, _EXP, _LASTBAD, _HASLAST, _HASTS = 0, 1, 2, 3, 4, 5, 6
_FS, _FL, _MSGID, _HLEN, _SIGLEN = 7, 8, 9, 10, 11
_TS, _LASTTS = 0, 1


@njit(cache=True)
def _parse(buf, st, known, crcx):  # pragma: no cover - compiled
    """One ``__parse_char_legacy`` call of pymavlink's robust parser on ``buf``."""
    bidx, blen = st[_BIDX], st[_BLEN]
    avail = blen - bidx
    hl = 10 if avail >= 1 and buf[bidx] == _FD else 6
    if avail >= 1 and buf[bidx] != _FE and buf[bidx] != _FD:
        bidx += 1
        while bidx < blen and buf[bidx] != _FE and buf[bidx] != _FD:
            bidx += 1
        st[_BIDX] = bidx
        st[_EXP] = hl + 2
        return _BAD
    magic, inc = 0, 0
    if avail >= 3:
        magic, inc = buf[bidx], buf[bidx + 2]
        e = np.int64(buf[bidx + 1])
        if magic == _FD and (inc & 1):
            e += 13
        st[_EXP] = e + hl + 2
    ex = st[_EXP]
    if ex >= hl + 2 and avail >= ex:
        fs = bidx
        st[_BIDX] = bidx + ex
        st[_EXP] = hl + 2
        st[_FS], st[_FL] = fs, ex
        if magic == _FD and (inc & 0xFE) != 0:
            return _BAD
        if buf[fs] != _FE:
            msgid = np.int64(buf[fs + 7]) | (np.int64(buf[fs + 8]) << 8) | (
                np.int64(buf[fs + 9]) << 16)
            hlen = 10
            sig = 13 if buf[fs + 2] & 1 else 0
        else:
            msgid = np.int64(buf[fs + 5])
            hlen = 6
            sig = 0
        st[_MSGID], st[_HLEN], st[_SIGLEN] = msgid, hlen, sig
        if msgid >= known.shape[0] or not known[msgid]:
            return _UNKNOWN
        c = np.int64(buf[fs + ex - sig - 2]) | (np.int64(buf[fs + ex - sig - 1]) << 8)
        if c != _crc(buf, fs + 1, fs + ex - sig - 2, crcx[msgid]):
            return _BAD
        return _MSG
    return _NONE


@njit(cache=True)
def _recv_msg(data, buf, st, ft, known, crcx):  # pragma: no cover - compiled
    """``mavlogfile.recv_msg``: the stamp (``pre_message``), then the parser fed the bytes
    it asks for until it returns something or the file ends; ``post_message``'s state."""
    n = data.shape[0]
    pos = st[_POS]
    if pos + 8 <= n:
        t = np.float64(_stamp(data, pos)) * 1.0e-6
        pos += 8
        if st[_HASLAST] and st[_LASTBAD] and abs(t - ft[_LASTTS]) > _3_DAYS:
            while abs(t - ft[_LASTTS]) > _3_DAYS and pos < n:
                pos += 1
                t = np.float64(_stamp(data, pos - 8)) * 1.0e-6
        ft[_TS] = t
        st[_HASTS] = 1
    else:
        pos = n
    while True:
        bidx, blen = st[_BIDX], st[_BLEN]
        need = st[_EXP] - (blen - bidx)
        if need <= 0:
            need = 1
        take = min(need, n - pos)
        if bidx > 0:  # keep the unparsed bytes at the front (pymavlink's buffer, moved)
            for j in range(blen - bidx):  # forward: never overwrites a byte still to move
                buf[j] = buf[bidx + j]
            blen -= bidx
            st[_BIDX] = 0
        buf[blen:blen + take] = data[pos:pos + take]
        st[_BLEN] = blen + take
        pos += take
        st[_POS] = pos
        kind = _parse(buf, st, known, crcx)
        if kind != _NONE:
            st[_LASTBAD] = 1 if kind == _BAD else 0
            if kind != _BAD:
                ft[_LASTTS] = ft[_TS]
                st[_HASLAST] = 1
            return kind
        if take == 0:
            return _NONE


@njit(cache=True)
def _read(data, known, crcx, sel, instance):  # pragma: no cover - compiled
    """The messages ``mavmmaplog`` + ``recv_match`` returns for the types with ``sel[id] ==
    2`` (``sel == 1``: read by it, not returned): per message its id, system, component,
    stamp and where its payload went in ``store``; and the index failure offset (-1)."""
    n = data.shape[0]
    buf = np.zeros(4096, dtype=np.uint8)
    st = np.zeros(12, dtype=np.int64)
    ft = np.zeros(2, dtype=np.float64)
    st[_EXP] = 8
    seen = np.zeros(known.shape[0], dtype=np.uint8)
    entries = np.empty(n // 16 + 2, dtype=np.int64)
    ne = 0
    ofs = 0
    fail = -1
    while ofs + 14 < n:
        mk = data[ofs + 8]
        pl = np.int64(data[ofs + 9])
        mlen = pl + 8
        dofs = 14
        if mk == _FE:
            mtype = np.int64(data[ofs + 13])
            mlen += 8
            dofs = 14
        elif mk == _FD:
            if ofs + 18 > n:
                break
            mtype = np.int64(data[ofs + 15]) | (np.int64(data[ofs + 16]) << 8) | (
                np.int64(data[ofs + 17]) << 16)
            mlen += 12
            dofs = 18
            if data[ofs + 10] & 1:
                mlen += 13
        else:
            ofs += 1
            continue
        if mtype >= known.shape[0] or not known[mtype]:
            ofs += mlen
            continue
        if seen[mtype] == 0:
            seen[mtype] = 1
            st[_POS] = ofs
            kind = _recv_msg(data, buf, st, ft, known, crcx)
            if kind == _NONE:  # pymavlink: AttributeError on the None it got
                fail = ofs
                break
            if kind == _MSG and instance[st[_MSGID]]:
                seen[mtype] = 2
        if seen[mtype] == 2 and ofs + dofs + pl > n:
            break
        if sel[mtype]:
            entries[ne] = ofs
            ne += 1
        ofs += mlen
    cap = n // 8 + 16
    ids = np.empty(cap, dtype=np.int64)
    src = np.empty((cap, 2), dtype=np.uint8)
    stamps = np.empty(cap, dtype=np.float64)
    starts = np.empty(cap, dtype=np.int64)
    lens = np.empty(cap, dtype=np.int64)
    store = np.empty(n + 512, dtype=np.uint8)
    k = 0
    sp = 0
    st[_POS] = 0
    if fail < 0:
        i = 0
        while True:
            if i < ne:
                st[_POS] = entries[i]
                i += 1
            kind = _recv_msg(data, buf, st, ft, known, crcx)
            if kind == _NONE:
                break
            if kind != _MSG or sel[st[_MSGID]] != 2:
                continue
            fs, fl, hlen, sig = st[_FS], st[_FL], st[_HLEN], st[_SIGLEN]
            pl = fl - hlen - 2 - sig
            if k == cap or sp + pl > store.shape[0]:  # re-read data (scans): grow
                cap2 = 2 * cap
                ids = np.concatenate((ids[:k], np.empty(cap2 - k, dtype=np.int64)))
                src2 = np.empty((cap2, 2), dtype=np.uint8)
                src2[:k] = src[:k]
                src = src2
                stamps = np.concatenate((stamps[:k], np.empty(cap2 - k, dtype=np.float64)))
                starts = np.concatenate((starts[:k], np.empty(cap2 - k, dtype=np.int64)))
                lens = np.concatenate((lens[:k], np.empty(cap2 - k, dtype=np.int64)))
                store = np.concatenate((store[:sp], np.empty(2 * store.shape[0] + 512,
                                                             dtype=np.uint8)))
                cap = cap2
            ids[k] = st[_MSGID]
            if hlen == 10:
                src[k, 0], src[k, 1] = buf[fs + 5], buf[fs + 6]
            else:
                src[k, 0], src[k, 1] = buf[fs + 3], buf[fs + 4]
            stamps[k] = ft[_TS] if st[_HASTS] else np.nan
            starts[k] = sp
            lens[k] = pl
            store[sp:sp + pl] = buf[fs + hlen:fs + hlen + pl]
            sp += pl
            k += 1
    return ids[:k], src[:k], stamps[:k], starts[:k], lens[:k], store[:sp], fail


@njit(cache=True)
def _gather(store, starts, lens, size):  # pragma: no cover - compiled
    """(n, size) bytes: each payload, zero-extended (MAVLink 2 truncation) or cut."""
    out = np.zeros((starts.shape[0], size), dtype=np.uint8)
    for i in range(starts.shape[0]):
        m = min(lens[i], size)
        out[i, :m] = store[starts[i]:starts[i] + m]
    return out


@njit(cache=True)
def walk(data):  # pragma: no cover - compiled
    """:func:`steadyaim.io.logs.tlog.walk_tlog` compiled: ``(packets, end, corrupt)``,
    ``corrupt`` an (n, 2) array of (offset, bytes skipped)."""
    n = data.shape[0]
    off = 0
    packets = 0
    skip_from = -1
    corrupt = np.empty((n // 2 + 1, 2), dtype=np.int64)
    nc = 0
    while off + 9 < n:
        o = off + 8
        size = -1
        if data[o] == _FE and o + 1 < n:
            size = 6 + np.int64(data[o + 1]) + 2
        elif data[o] == _FD and o + 2 < n:
            size = 10 + np.int64(data[o + 1]) + 2 + (13 if data[o + 2] & 1 else 0)
        if size >= 0:
            t = _stamp(data, off)
            if t > 0 and np.float64(t) < 4.2e15:
                if off + 8 + size > n:
                    break
                if skip_from >= 0:
                    corrupt[nc, 0], corrupt[nc, 1] = skip_from, off - skip_from
                    nc += 1
                    skip_from = -1
                off += 8 + size
                packets += 1
                continue
        if skip_from < 0:
            skip_from = off
        off += 1
    if skip_from >= 0:
        corrupt[nc, 0], corrupt[nc, 1] = skip_from, off - skip_from
        nc += 1
    return packets, off, corrupt[:nc]


_STRUCT = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "q": "<i8",
           "Q": "<u8", "f": "<f4", "d": "<f8", "c": "S1"}


@functools.lru_cache(maxsize=4)
def _dialect(name: str):
    """(module, known, crc extras, instance flags) of pymavlink's MAVLink 2 ``name``."""
    import importlib

    mod = importlib.import_module(f"pymavlink.dialects.v20.{name}")
    known = np.zeros(_NIDS, dtype=np.uint8)
    crcx = np.zeros(_NIDS, dtype=np.uint8)
    inst = np.zeros(_NIDS, dtype=np.uint8)
    for k, cls in mod.mavlink_map.items():
        if k < _NIDS:
            known[k], crcx[k] = 1, cls.crc_extra
            inst[k] = cls.instance_field is not None
    return mod, known, crcx, inst


@functools.lru_cache(maxsize=8)
def _tables(dialect: str, types: tuple):
    """Everything :func:`read_records` needs of a dialect and a type list, built once per
    process: :func:`_dialect`'s tables, which ids are read (``sel``: 2 = returned, 1 = read
    by pymavlink, not returned), per wanted type the dialect has ``(name, id, class, wire
    dtype)``, and the type names by id (an object array: ``names[ids]``)."""
    mod, known, crcx, inst = _dialect(dialect)
    by_name = {cls.msgname: (k, cls) for k, cls in mod.mavlink_map.items() if k < _NIDS}
    sel = np.zeros(_NIDS, dtype=np.uint8)
    for name in ("HEARTBEAT", "PARAM_VALUE"):  # pymavlink's skip_to_type reads these too
        if name in by_name:
            sel[by_name[name][0]] = 1
    wanted = []
    for t in types:
        if t in by_name:
            k, cls = by_name[t]
            sel[k] = 2
            wanted.append((t, k, cls, _dtype(cls)))
    names = np.empty(_NIDS, dtype=object)
    for n, (k, _) in by_name.items():
        names[k] = n
    return known, crcx, inst, sel, tuple(wanted), names


def _dtype(cls) -> np.dtype:
    """The wire layout of a pymavlink message class (its ``unpacker`` format)."""
    fmt = cls.unpacker.format
    parts = re.findall(r"(\d*)([a-zA-Z])", fmt[1:] if fmt[0] in "<>=!@" else fmt)
    names = list(cls.ordered_fieldnames)
    if len(parts) != len(names):
        raise LogFormatError(f"MAVLink {cls.msgname}: format {fmt!r} not understood")
    formats = []
    for (count, ch), _name in zip(parts, names):
        if ch == "s":
            formats.append(f"S{count or 1}")
        elif ch in _STRUCT:
            formats.append(_STRUCT[ch] if not count else f"({count},){_STRUCT[ch]}")
        else:
            raise LogFormatError(f"MAVLink {cls.msgname}: format char {ch!r} not understood")
    dt = np.dtype({"names": names, "formats": formats})
    if dt.itemsize != cls.unpacker.size:
        raise LogFormatError(f"MAVLink {cls.msgname}: layout is not {cls.unpacker.size} bytes")
    return dt


@dataclass
class TlogRecords:
    """The messages of some types of one tlog, as pymavlink's reader returns them.

    Attributes
    ----------
    path : str
    order : ndarray of str
        Type name of each message in the order pymavlink returns them.
    messages : dict of str -> dict of str -> ndarray
        For each wanted type present: field name -> values (n,) in that order (int64 for
        integer fields, float64 for float fields, (n, k) for array fields, bytes for
        strings) and ``_sysid``, ``_compid``, ``_timestamp`` (the receive stamp, s) and
        ``_seq`` (position in ``order``).
    """

    path: str
    order: np.ndarray
    messages: dict = field(default_factory=dict)


def read_records(path, types, fields=None) -> TlogRecords:
    """Read the messages of ``types`` (MAVLink message names) from a tlog, as pymavlink's
    ``mavmmaplog`` + ``recv_match(type=types)`` reads them (module doc); ``fields``: per
    type the field names to return (those the type has; None or a type not in it: every
    field).

    Raises
    ------
    LogFormatError
        Empty file; or where pymavlink's indexer fails (a first message of a type it
        cannot read, at the end of a cut file).
    FileNotFoundError
    """
    from pymavlink import mavutil

    p = os.fspath(path)
    data = np.fromfile(p, dtype=np.uint8)
    if data.size == 0:
        raise LogFormatError(f"{p}: empty file")
    known, crcx, inst, sel, wanted, names = _tables(mavutil.current_dialect, tuple(types))
    ids, src, stamps, starts, lens, store, fail = _read(data, known, crcx, sel, inst)
    if fail >= 0:
        raise LogFormatError(
            f"{p}: telemetry log damaged: the first message of a type at offset {fail} "
            "cannot be read (pymavlink's indexer fails there)")
    out = TlogRecords(path=p, order=names[ids])
    for t, k, cls, dt in wanted:
        idx = np.flatnonzero(ids == k)
        if not idx.size:
            continue
        rec = _gather(store, starts[idx], lens[idx], dt.itemsize).view(dt).reshape(-1)
        cols: dict = {}
        only = fields.get(t) if fields is not None else None
        for name in cls.fieldnames:
            if only is not None and name not in only:
                continue
            v = rec[name]
            kind = v.dtype.kind
            cols[name] = (v.astype(np.float64) if kind == "f" else
                          v.astype(np.int64) if kind in "iu" and v.dtype != np.uint64 else
                          v.copy())
        cols["_sysid"] = src[idx, 0].astype(np.int64)
        cols["_compid"] = src[idx, 1].astype(np.int64)
        cols["_timestamp"] = stamps[idx]
        cols["_seq"] = idx
        out.messages[t] = cols
    return out
