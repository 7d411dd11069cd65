"""Reading input files through the shared rules (docs/errors.md): the one place a
user's file is opened for reading.

:func:`read_bytes` and :func:`read_text` read a regular, bounded file (checked by
:func:`steadyaim._validate.regular_file` first, so ``/dev/zero``, a FIFO or a
directory is an :class:`~steadyaim._validate.InputError` naming it, never a hang);
:func:`read_csv` and :func:`read_toml` parse it, every error naming the file (and the
line and column).

Output paths have one rule too (docs/errors.md, "Output paths"): :func:`output_file` and
:func:`output_dir` check a path before anything is computed (a regular file, or a new one
in an existing writable folder; never a device, FIFO, socket or directory; an empty path is
an error), and :func:`replace_file` rewrites a file atomically without ever replacing
anything but a regular file.
"""

from __future__ import annotations

import csv as _csv
import io as _io
import math as _math
import os as _os
import re
import stat as _stat
from pathlib import Path as _Path

import numpy as np

from steadyaim._validate import (
    MAX_CONFIG_BYTES,
    MAX_TEXT_BYTES,
    InputError,
    regular_file,
)

__all__ = ["CsvTable", "MAX_CSV_COLUMNS", "MAX_NESTING", "check_nesting", "open_output",
           "output_dir", "output_file", "read_bytes", "read_csv", "read_text", "read_toml",
           "replace_file", "write_output"]

#: Deepest nesting of arrays and tables (TOML: inline ones and dotted keys too; JSON: arrays
#: and objects) accepted in a configuration file or a request body. Real ones nest 2 or 3
#: deep; the parsers recurse once per level, so a hostile file nested thousands deep would
#: end in a RecursionError instead of a message.
MAX_NESTING = 64
#: Most columns in a CSV input (the widest real one, a DJI export, has 237; `filter` works
#: on all its columns at once, O(n³): 1000 columns cost it seconds, 5000 minutes).
MAX_CSV_COLUMNS = 512

_JSON_TOKENS = re.compile(r'"(?:\\.|[^"\\])*"?|[\[\]{}]')
_TOML_TOKENS = re.compile(
    r'"""(?:\\[\s\S]|[^\\])*?(?:"""|$)|\'\'\'[\s\S]*?(?:\'\'\'|$)'
    r'|"(?:\\.|[^"\\\n])*"?|\'[^\'\n]*\'?|#[^\n]*|[\[\]{}]')


def check_nesting(text: str, what: str, *, lang: str = "toml", limit: int = MAX_NESTING) -> None:
    """Refuse ``text`` (TOML or JSON, by ``lang``) whose brackets nest deeper than ``limit``,
    before any parser recurses into it: one regular-expression pass that skips strings
    (and TOML comments) and counts ``[``/``{`` against ``]``/``}``. An InputError names
    ``what`` and the limit."""
    depth = 0
    for m in (_TOML_TOKENS if lang == "toml" else _JSON_TOKENS).finditer(text):
        c = m.group()
        if c in ("[", "{"):
            depth += 1
            if depth > limit:
                raise InputError(f"{what} nests arrays or tables deeper than the limit of "
                                 f"{limit} levels (at character {m.start()})")
        elif c in ("]", "}"):
            depth = max(depth - 1, 0)


def _depth(obj, what: str, limit: int) -> None:
    """:func:`check_nesting` for a parsed document (dotted TOML keys nest without brackets),
    walked without recursion."""
    stack = [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if d > limit:
            raise InputError(f"{what} nests arrays or tables deeper than the limit of {limit} "
                             "levels")
        if isinstance(o, dict):
            stack.extend((v, d + 1) for v in o.values() if isinstance(v, (dict, list)))
        elif isinstance(o, list):
            stack.extend((v, d + 1) for v in o if isinstance(v, (dict, list)))


def read_bytes(path, what: str = "input file", *, max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """The content of a regular file of at most ``max_bytes`` (checked by :func:`regular_file`)."""
    p = regular_file(path, what, max_bytes=max_bytes)
    try:
        with p.open("rb") as f:
            data = f.read(max_bytes + 1)  # a file that grew since the stat is still bounded
    except PermissionError:
        raise InputError(f"{what} {p}: permission denied") from None
    except OSError as e:
        raise InputError(f"{what} {p}: cannot be read ({e.strerror or e})") from None
    if len(data) > max_bytes:
        raise InputError(f"{what} {p} is larger than the limit of {max_bytes} bytes")
    return data


def read_text(path, what: str = "input file", *, max_bytes: int = MAX_TEXT_BYTES,
              kind: str = "text file") -> str:
    """A UTF-8 text file (an Excel byte-order mark is dropped) of at most ``max_bytes``.

    A file that is not UTF-8 text, or holds NUL bytes (binary data), is an
    :class:`InputError` naming the file and the offset of the first bad byte.
    """
    data = read_bytes(path, what, max_bytes=max_bytes)
    p = _Path(path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(f"{what} {p} is not a {kind} (byte 0x{data[e.start]:02x} at offset "
                         f"{e.start} is not UTF-8); is it the right file?") from None
    nul = text.find("\x00")
    if nul >= 0:
        raise InputError(f"{what} {p} is not a {kind} (a NUL byte at character {nul}: "
                         "binary data)")
    return text


class CsvTable:
    """A CSV file read by :func:`read_csv`: ``header`` (stripped names), ``rows``
    (lists of stripped cells, each as long as the header), ``lines`` (1-based line of
    each row in the file), ``warnings`` (ragged rows) and ``path``."""

    def __init__(self, path, what, header, rows, lines, warnings):
        self.path, self.what = path, what
        self.header, self.rows, self.lines, self.warnings = header, rows, lines, warnings

    def __len__(self) -> int:
        return len(self.rows)

    def index(self, name: str, *, case: bool = True) -> int:
        if case:
            return self.header.index(name)
        return [h.lower() for h in self.header].index(name.lower())

    def column(self, name: str, *, case: bool = True) -> np.ndarray:
        """Column ``name`` as float64: empty / ``nan`` cells are NaN (dropouts); ``inf``
        or text is an InputError naming the file, the line and the column."""
        return self.numeric([self.index(name, case=case)])[:, 0]

    def numeric(self, idx) -> np.ndarray:
        """Columns ``idx`` (positions) as an (N, len(idx)) float64 array (see :meth:`column`)."""
        out = np.empty((len(self.rows), len(idx)))
        for r, row in enumerate(self.rows):
            for j, i in enumerate(idx):
                cell = row[i]
                if cell == "" or cell.lower() == "nan":
                    out[r, j] = np.nan
                    continue
                try:
                    v = float(cell)
                except ValueError:
                    raise InputError(f"{self.path} line {self.lines[r]}: column "
                                     f"{self.header[i]} is not a number: {cell[:40]!r}"
                                     ) from None
                if not _math.isfinite(v):  # "inf", "-Infinity", "1e999"; "nan" handled above
                    raise InputError(f"{self.path} line {self.lines[r]}: column "
                                     f"{self.header[i]} is infinite ({cell[:40]!r}); leave the "
                                     "cell empty for a missing value")
                out[r, j] = v
        return out


def read_csv(path, what: str = "CSV file", *, max_bytes: int = MAX_TEXT_BYTES) -> CsvTable:
    """Read a CSV file with a header line through the shared rules.

    - a regular, bounded, UTF-8 file (:func:`read_text`); a byte-order mark is dropped;
    - the header: at least one name; a name given twice is an error;
    - blank lines are skipped; a row with FEWER cells than the header is padded with
      empty cells (dropouts) and counted in ``warnings`` (the first line named); a
      row with MORE non-empty cells than the header is an error (data under no name);
    - a malformed CSV (e.g. a field too large) is an error naming the line.
    """
    text = read_text(path, what, max_bytes=max_bytes, kind="text CSV file")
    p = _Path(path)
    reader = _csv.reader(_io.StringIO(text, newline=""))
    try:
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise InputError(f"{what} {p}: empty file (no header line)") from None
        if not any(header):
            raise InputError(f"{what} {p}: the header line (line 1) has no column names")
        if len(header) > MAX_CSV_COLUMNS:
            raise InputError(f"{what} {p}: the header has {len(header)} columns; the limit is "
                             f"{MAX_CSV_COLUMNS}")
        seen: dict[str, int] = {}
        for k, h in enumerate(header):
            if h and h in seen:
                raise InputError(f"{what} {p}: column {h!r} appears twice in the header "
                                 f"(columns {seen[h] + 1} and {k + 1})")
            seen[h] = k
        width = len(header)
        rows, lines = [], []
        short, first_short = 0, None
        for row in reader:
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) > MAX_CSV_COLUMNS and len(row) > width + 1:
                raise InputError(f"{what} {p} line {reader.line_num}: {len(row)} cells; the "
                                 f"limit is {MAX_CSV_COLUMNS} (and the header has {width})")
            cells = [c.strip() for c in row]
            if len(cells) > width:
                extra = cells[width:]
                if any(extra):
                    raise InputError(
                        f"{what} {p} line {reader.line_num}: {len(cells)} cells, but the header "
                        f"has {width} columns")
                cells = cells[:width]
            elif len(cells) < width:
                short += 1
                first_short = first_short or reader.line_num
                cells += [""] * (width - len(cells))
            rows.append(cells)
            lines.append(reader.line_num)
    except _csv.Error as e:
        raise InputError(f"{what} {p} line {reader.line_num}: not a valid CSV ({e})") from None
    warns = []
    if short:
        warns.append(f"{p}: {short} row(s) with fewer cells than the header's {width} (first: "
                     f"line {first_short}); the missing cells are treated as dropouts")
    return CsvTable(p, what, header, rows, lines, warns)


def read_toml(path, what: str = "TOML file", *, max_bytes: int = MAX_CONFIG_BYTES) -> dict:
    """A TOML file as a dict: regular, bounded, UTF-8, valid TOML nested at most
    :data:`MAX_NESTING` deep; errors name the file."""
    import sys as _sys

    if _sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib

    text = read_text(path, what, max_bytes=max_bytes, kind="text TOML file")
    where = f"{what} {_Path(path)}"
    check_nesting(text, where)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{where} is not valid TOML: {e}") from None
    except RecursionError:  # a nesting the scan did not see (it skips what looks a string)
        raise InputError(f"{where} nests arrays or tables deeper than the limit of "
                         f"{MAX_NESTING} levels") from None
    _depth(data, where, MAX_NESTING)
    return data


# --------------------------------------------------------------------------- output paths


def _kind(mode: int) -> str:
    return ("a directory" if _stat.S_ISDIR(mode) else "a FIFO" if _stat.S_ISFIFO(mode)
            else "a socket" if _stat.S_ISSOCK(mode)
            else "a device" if _stat.S_ISCHR(mode) or _stat.S_ISBLK(mode)
            else "a regular file" if _stat.S_ISREG(mode) else "not a file")


def _out_stat(p: _Path, what: str):
    """``os.stat`` of ``p`` (following links), None if nothing is there; a dangling link
    or an unusable path is an InputError."""
    try:
        return p.stat()
    except FileNotFoundError:
        if p.is_symlink():
            raise InputError(f"{what} {p} is a dangling symbolic link") from None
        return None
    except (OSError, ValueError) as e:  # ENAMETOOLONG, ELOOP, ENOTDIR, NUL in the path
        raise InputError(f"{what} {p}: cannot create or write it "
                         f"({getattr(e, 'strerror', None) or e})") from None


def _writable_dir(d: _Path, what: str, p: _Path) -> None:
    if not _os.access(d, _os.W_OK | _os.X_OK):
        raise InputError(f"{what} {p}: the folder {d} is not writable (permission denied)")


def _out_path(path, what: str, give: str) -> _Path:
    """``path`` (str, bytes or path-like) as a Path; an empty one is an InputError."""
    if isinstance(path, bytes):
        path = _os.fsdecode(path)
    if not str(path).strip():
        raise InputError(f"{what}: empty path (give {give})")
    return _Path(path)


def output_file(path, what: str = "output file") -> _Path:
    """``path`` checked as a file to write: an existing regular, writable file or a new file
    in an existing, writable folder. A directory, device (``/dev/full``), FIFO or socket, a
    missing folder or an empty path is an :class:`InputError` naming ``what`` and the path
    (before anything is computed; nothing is created)."""
    p = _out_path(path, what, "a file name")
    st = _out_stat(p, what)
    if st is not None:
        if not _stat.S_ISREG(st.st_mode):
            raise InputError(f"{what} {p} is {_kind(st.st_mode)}, not a regular file to write")
        if not _os.access(p, _os.W_OK):
            raise InputError(f"{what} {p}: not writable (permission denied)")
        return p
    d = p.parent
    dst = _out_stat(d, what)
    if dst is None:
        raise InputError(f"{what} {p}: the folder {d} does not exist")
    if not _stat.S_ISDIR(dst.st_mode):
        raise InputError(f"{what} {p}: {d} is {_kind(dst.st_mode)}, not a folder")
    _writable_dir(d, what, p)
    return p


def output_dir(path, what: str = "output directory", *, create: bool = False) -> _Path:
    """``path`` checked as a directory to write into: an existing, writable directory, or
    one that can be made (its nearest existing ancestor is a writable directory); made now
    with ``create=True``. Anything else (a file, a device, an empty path) is an
    :class:`InputError` naming ``what`` and the path."""
    p = _out_path(path, what, "a directory, e.g. .")
    st = _out_stat(p, what)
    if st is not None:
        if not _stat.S_ISDIR(st.st_mode):
            raise InputError(f"{what} {p} exists and is {_kind(st.st_mode)}, not a directory")
        _writable_dir(p, what, p)
        return p
    a = p.parent
    while True:
        ast = _out_stat(a, what)
        if ast is not None:
            break
        if a.parent == a:
            break
        a = a.parent
    if ast is None or not _stat.S_ISDIR(ast.st_mode):
        raise InputError(f"{what} {p}: {a} is {_kind(ast.st_mode) if ast else 'missing'}, "
                         "not a folder")
    _writable_dir(a, what, p)
    if create:
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(f"{what} {p}: cannot create the directory ({e.strerror or e})"
                             ) from None
    return p


def replace_file(path, data, what: str = "output file") -> None:
    """Rewrite ``path`` with ``data`` (str: UTF-8, or bytes) atomically: a temporary file
    beside it, then ``os.replace``. The target (a symbolic link's target, so the link stays)
    must be a regular file or absent: a device, FIFO, socket or directory is never replaced
    (:class:`InputError`; ``/dev/full`` run as root used to become a regular file)."""
    import tempfile

    real = _Path(_os.path.realpath(path))
    output_file(real, what)
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    fd, tmp = tempfile.mkstemp(dir=real.parent, prefix=f".{real.name}.", suffix=".tmp")
    try:
        with _os.fdopen(fd, "wb") as f:
            f.write(raw)
        st = _out_stat(real, what)  # again, just before: it may have changed meanwhile
        if st is not None and not _stat.S_ISREG(st.st_mode):
            raise InputError(f"{what} {real} is {_kind(st.st_mode)}, not a regular file to "
                             "write")
        _os.replace(tmp, real)
    except BaseException:
        try:
            _os.unlink(tmp)
        except OSError:
            pass
        raise


def open_output(path, mode: str = "w", what: str = "output file", **kwargs):
    """``open(path, mode)`` for writing, as the output-path rule says at write time: the
    file is opened without truncation and non-blocking, and only if the descriptor is a
    regular file is it truncated and handed out; a device, FIFO, socket or directory that
    sits at ``path`` (also one planted at a derived name inside an output directory, after
    the start-up check of :func:`output_file`/:func:`output_dir`) is never written: an
    :class:`InputError` naming ``what`` and the path. ``mode``: ``"w"``/``"wb"``;
    ``kwargs`` go to :func:`open` (``newline``, ``encoding``)."""
    import fcntl

    if mode not in ("w", "wb"):
        raise ValueError(f"open_output writes ('w' or 'wb'); got mode {mode!r}")
    p = _Path(path)
    if p.is_symlink() and not p.exists():  # O_CREAT would make a file where it points
        raise InputError(f"{what} {p} is a dangling symbolic link: not written")
    try:
        fd = _os.open(p, _os.O_WRONLY | _os.O_CREAT | _os.O_NONBLOCK | _os.O_CLOEXEC, 0o666)
    except OSError as e:  # a FIFO without a reader (ENXIO), a directory (EISDIR), ...
        st = _out_stat(p, what)
        kind = _kind(st.st_mode) if st is not None else "not writable"
        raise InputError(f"{what} {p} is {kind}: not written "
                         f"({e.strerror or e})") from None
    try:
        st = _os.fstat(fd)
        if not _stat.S_ISREG(st.st_mode):
            raise InputError(f"{what} {p} is {_kind(st.st_mode)}, not a regular file: "
                             "not written")
        _os.ftruncate(fd, 0)
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~_os.O_NONBLOCK)
        if "b" not in mode:
            kwargs.setdefault("encoding", "utf-8")
        # the checked descriptor, as a file whose ``name`` is the path (as open() gives)
        return open(p, mode, opener=lambda *_: fd, **kwargs)
    except BaseException:
        _os.close(fd)
        raise


def write_output(path, data, what: str = "output file") -> None:
    """Write ``data`` (str: UTF-8, or bytes) to ``path`` through :func:`open_output`."""
    with open_output(path, "wb" if isinstance(data, (bytes, bytearray)) else "w", what) as f:
        f.write(data)
