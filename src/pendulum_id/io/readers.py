"""Read a recording file into a :class:`~pendulum_id.core.recording.Recording`.

ObsPy-style: every format has a cheap "is this my format?" check on the header and the first
data rows, and :func:`read_recording` takes the first format in :data:`FORMATS` whose check
passes (or the one forced by ``fmt``).

Both formats are a text table with a header line naming the columns:

``"text"``
    Accelerations in m/s^2 (docs/design.md §5): columns t (s), a_t, a_n.
``"counts"``
    Raw ADIS16006 counts, 12-bit offset binary (docs/design.md §3 item 1), converted to m/s^2 with a
    per-axis offset and scale (default 2048 counts at 0 g, 256 counts per g) that a
    calibration file may override.

The table may be separated by commas, semicolons, tabs or whitespace (sniffed from the header
line); lines starting with ``#`` and blank lines are skipped. In a semicolon-separated file a
decimal comma is accepted. Every problem raises :class:`~pendulum_id.core.errors.InputError` with
a one-line message naming the file and, where it applies, the line and the field.

Two readers read a text table. With pyarrow installed (the ``fast`` extra) a plain delimited
table is read by its CSV reader (:func:`_columnar_table`); anything it is not sure of (a
field that is not a number, a ragged row, a blank or comment line, a value that is not
finite, whitespace separation, decimal commas) goes to the careful reader, which reads it or
names the bad line. The two give the same arrays bit for bit.

The same tables come as binary files too, their columns named arrays (found by the same
names and aliases, units converted alike): Parquet (``_is_parquet``/``_read_parquet``,
needs pyarrow) and NumPy ``.npz`` (``_is_npz``/``_read_npz``). Their messages give the row
number from 1 where a text file has its line number.
"""

from __future__ import annotations

import json
import math
import re
import sys
import tomllib
import warnings
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field
from itertools import repeat
from pathlib import Path
from typing import Any

import numpy as np

from pendulum_id.core.errors import InputError
from pendulum_id.core.physics import (
    ADIS_COUNTS_PER_G,
    ADIS_MAX_COUNT,
    ADIS_ZERO_COUNT,
    STANDARD_GRAVITY,
    counts_to_acceleration,
)
from pendulum_id.core.recording import Recording, StepMedian
from pendulum_id.core.validation import check_rate, shorten
from pendulum_id.io.kinds import (  # phone, IMU formats
    parse_pauses,
    read_xyz,
    sniff_delimiter,
    sniff_format,
)
from pendulum_id.io.timing import repair_time
from pendulum_id.io.units import acceleration_scale, time_scale

__all__ = ["FORMATS", "read_recording", "load_calibration", "default_calibration"]

#: Header names (after normalisation) recognised for each column, in order of preference.
ALIASES: dict[str, tuple[str, ...]] = {
    "t": ("t", "time"),
    "a_t": ("a_t", "at", "x", "ax"),
    "a_n": ("a_n", "an", "y", "ay"),
}
_ROLE_WORDS = {"t": "time", "a_t": "tangential", "a_n": "normal"}
#: Number of data rows the format checks look at.
HEAD_ROWS = 50
_QUOTES = "\"'"
_UNIT = re.compile(r"\s*[(\[][^)\]]*[)\]]$")


# ----------------------------------------------------------------------------- file and header

def _read_text(path: Path, name: str) -> str:
    """The file's text, or an InputError saying why it cannot be had."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{name}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{name}: is a directory, not a file") from None
    except PermissionError:
        raise InputError(f"{name}: permission denied") from None
    except OSError as e:
        raise InputError(f"{name}: cannot read: {e.strerror or e}") from None
    nul = raw.find(b"\0")
    if nul >= 0:
        line = raw.count(b"\n", 0, nul) + 1
        raise InputError(f"{name}:{line}: not a text file (binary data)")
    return _decode(raw, name)


#: Files of a phyphox export that hold no measurements.
EXPORT_META = {"time.csv", "device.csv", "segments.csv"}
#: The largest member of a zip export that is read (bytes).
MAX_EXPORT_MEMBER = 1 << 30


def _starts_with(path: Path, magic: bytes) -> bool:
    """Whether the file ``path`` begins with the bytes ``magic`` (False if unreadable)."""
    try:
        with path.open("rb") as fh:
            return fh.read(len(magic)) == magic
    except OSError:
        return False


def _is_zip(path: Path) -> bool:
    """Whether ``path`` is a zip archive (phyphox's default export)."""
    return _starts_with(path, b"PK\x03\x04")


def _decode(raw: bytes, name: str) -> str:
    """UTF-8 text (a BOM dropped) with every line ending a newline: Windows (CR LF) and
    classic Mac (CR alone) alike."""
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        raise InputError(f"{name}:{line}: not UTF-8 text (byte 0x{raw[e.start]:02x})") from None
    return text.replace("\r\n", "\n").replace("\r", "\n") if "\r" in text else text


def _read_export(path: Path, name: str) -> tuple[str, str, list[float]]:
    """The measurements of a phyphox export, a folder or a zip archive: (text, name, pauses).

    The data file is the CSV whose header a phone format recognises (the first in name
    order); the run boundaries come from ``time.csv`` (or ``meta/time.csv``).
    """
    members: dict[str, Callable[[], bytes]] = {}
    if path.is_dir():
        for p in sorted(path.rglob("*.csv")):
            members[str(p.relative_to(path))] = p.read_bytes
        where = f"{name}/"
    else:
        try:
            zf = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, OSError) as e:
            raise InputError(f"{name}: not a readable zip archive ({shorten(str(e), 60)})") \
                from None
        for info in sorted(zf.infolist(), key=lambda i: i.filename):
            if info.filename.lower().endswith(".csv") and not info.is_dir():
                if info.file_size > MAX_EXPORT_MEMBER:
                    raise InputError(f"{name}!{info.filename}: {info.file_size} bytes, more "
                                     "than a recording holds")
                members[info.filename] = (lambda i=info: zf.read(i))
        where = f"{name}!"
    chosen = None
    for member, read in members.items():
        base = member.replace("\\", "/").rsplit("/", 1)[-1].lower()
        try:
            if base in EXPORT_META or chosen is not None:
                continue
            text = _decode(read(), where + member)
        except (OSError, RuntimeError, ValueError) as e:
            raise InputError(f"{where}{member}: cannot read: {shorten(str(e), 60)}") from None
        head = next((ln for ln in text.split("\n")
                     if ln.strip() and not ln.lstrip().startswith("#")), "")
        if sniff_format(head, where + member) is not None:
            chosen = (text, where + member, member)
    if chosen is None:
        kind = "folder" if path.is_dir() else "zip archive"
        raise InputError(f"{name}: a {kind} with no phyphox or MetaMotion CSV in it "
                         f"({len(members)} CSV files)")
    # the run boundaries of that export: its time.csv, beside it or in meta/
    folder = chosen[2].replace("\\", "/").rpartition("/")[0]
    pauses: list[float] = []
    for cand in (f"{folder}/time.csv" if folder else "time.csv",
                 f"{folder}/meta/time.csv" if folder else "meta/time.csv"):
        match = next((m for m in members if m.replace("\\", "/").lower() == cand.lower()),
                     None)
        if match is not None:
            try:
                pauses = parse_pauses(_decode(members[match](), where + match))
            except (OSError, RuntimeError, ValueError, InputError):
                pauses = []         # the boundaries are a hint: the data stand without them
            break
    return chosen[0], chosen[1], pauses


def _normalize(name: str) -> str:
    """Column name for matching: no quotes, surrounding blanks or trailing unit; lower case."""
    s = name.strip().strip(_QUOTES).strip()
    s = _UNIT.sub("", s).strip().strip(_QUOTES).strip()
    return s.lower()


def _split_header(header: str, delimiter: str | None) -> list[str]:
    """Header fields; with whitespace separation a unit like ``(m / s^2)`` stays attached."""
    if delimiter is not None:
        return [f.strip().strip(_QUOTES).strip() for f in header.split(delimiter)]
    out: list[str] = []
    for tok in header.split():
        unclosed = out and (out[-1].count("(") + out[-1].count("[")
                            > out[-1].count(")") + out[-1].count("]"))
        if out and (tok[0] in "([" or unclosed):
            out[-1] += " " + tok
        else:
            out.append(tok)
    return [f.strip(_QUOTES) for f in out]


def _listing(names: Sequence[str], limit: int = 120) -> str:
    """The names joined by commas, cut to about ``limit`` characters."""
    text = ", ".join(str(n)[:40] for n in names[:12])
    if len(names) > 12:
        text += f", ... ({len(names)} in all)"
    return text if len(text) <= limit else text[:limit] + "..."


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


# ----------------------------------------------------------------------------- columns

def _find_columns(names: list[str], columns: str | Sequence[str] | None,
                  name: str) -> dict[str, int | None]:
    """Index of the time (or None), tangential and normal column in the header."""
    keys = [_normalize(n) for n in names]
    listing = _listing(names)
    if columns is None:
        cols = {role: next((keys.index(a) for a in aliases if a in keys), None)
                for role, aliases in ALIASES.items()}
        for role in ("a_t", "a_n"):
            if cols[role] is None:
                raise InputError(f"{name}: no {_ROLE_WORDS[role]} column (looked for "
                                 f"{', '.join(ALIASES[role])}); columns are: {listing}")
        return cols
    wanted = [c.strip() for c in columns.split(",")] if isinstance(columns, str) else list(columns)
    if len(wanted) not in (2, 3):
        raise InputError(f"{name}: --columns needs 2 names (tangential, normal) or 3 "
                         f"(time, tangential, normal), got {len(wanted)}: {_listing(wanted)}")
    roles = ("t", "a_t", "a_n") if len(wanted) == 3 else ("a_t", "a_n")
    cols: dict[str, int | None] = {"t": None}
    for role, want in zip(roles, wanted):
        if _normalize(want) not in keys:
            raise InputError(f"{name}: no column {shorten(want, 40)} for {_ROLE_WORDS[role]}; "
                             f"columns are: {listing}")
        cols[role] = keys.index(_normalize(want))
    return cols


# ----------------------------------------------------------------------------- table body

@dataclass
class _Table:
    """A parsed header and the lines under it.

    ``rows`` indexes the data lines in ``body`` (no blank or comment lines), ``linenos`` holds
    their line numbers in the file, ``text`` is the body for the fast pass.
    """

    name: str
    delimiter: str | None
    names: list[str]
    cols: dict[str, int | None]
    body: list[str]
    rows: np.ndarray
    linenos: np.ndarray
    text: str
    #: the used columns already parsed (the columnar reader, a binary format), else None
    values: np.ndarray | None = None
    #: a binary table (Parquet, .npz): no delimiter, rows numbered from 1 in the messages
    binary: bool = False

    @property
    def used(self) -> list[int]:
        """Column indices of t (if any), a_t, a_n, in that order."""
        return [i for i in self.cols.values() if i is not None]

    def parse(self, rows: int | None = None) -> np.ndarray:
        """Values of the used columns of the first ``rows`` data rows (all if None).

        A fast numpy pass; only when it fails, a line-by-line pass that reports the bad line.
        """
        if self.values is not None:
            return self.values[:rows]
        if rows is None:
            fast = self._parse_fast()
            if fast is not None:
                return fast
        return self._parse_slow([self.body[i] for i in self.rows[:rows]], self.linenos[:rows])

    def _parse_fast(self) -> np.ndarray | None:
        text, d = self.text, self.delimiter
        if d is not None:
            if _has_empty_field(text, d):
                return None  # then a field holding two numbers could go unnoticed
            text = text.replace(d, " ")
            if d == ";":
                text = text.replace(",", ".")
        ncol = len(self.names)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # numpy < 2.x only warns on unparsed text
                flat = np.fromstring(text, sep=" ")
        except (ValueError, DeprecationWarning):
            return None
        if flat.size != len(self.rows) * ncol:
            return None  # a field holding more than one token, e.g. '1 2'
        values = flat.reshape(-1, ncol)[:, self.used]
        return values if np.isfinite(values).all() else None

    def _parse_slow(self, lines: list[str], linenos: np.ndarray) -> np.ndarray:
        used = self.used
        out = np.empty((len(lines), len(used)))
        for r, (line, lineno) in enumerate(zip(lines, linenos)):
            fields = line.split(self.delimiter)
            for c, j in enumerate(used):
                out[r, c] = self._number(fields[j], int(lineno), self.names[j])
        return out

    def _number(self, field: str, lineno: int, column: str) -> float:
        s = field.strip().strip(_QUOTES).strip()
        if self.delimiter == ";":
            s = s.replace(",", ".")
        where = f"{self.name}:{lineno}: field {shorten(column, 40)}"
        if not s:
            raise InputError(f"{where}: missing value")
        try:
            v = float(s)
        except ValueError:
            raise InputError(f"{where}: could not convert {shorten(s)} to a number") from None
        if not math.isfinite(v):
            raise InputError(f"{where}: not a finite number ({shorten(s)})")
        return v


def _has_empty_field(text: str, delimiter: str) -> bool:
    """Whether some field between delimiters is empty or blank (checked at C speed)."""
    d = delimiter
    squeezed = text.replace(" ", "").replace("\t", "") if d != "\t" else text.replace(" ", "")
    return (squeezed.startswith(d) or squeezed.endswith(d)
            or any(pair in squeezed for pair in (d + d, "\n" + d, d + "\n", d + "\r")))


def _open_table(text: str, name: str, columns: str | Sequence[str] | None) -> _Table:
    """Find the header, the columns and the data lines; check every row's field count."""
    lines = text.split("\n")
    offset = 0
    for h, line in enumerate(lines):
        if line.strip() and not line.lstrip().startswith("#"):
            break
        offset += len(line) + 1
    else:
        raise InputError(f"{name}: file is empty" if not text.strip()
                         else f"{name}: no header line (only comments)")
    header = lines[h].strip()
    delimiter = sniff_delimiter(header)
    names = _split_header(header, delimiter)
    if all(_is_number(f) for f in names):
        raise InputError(f"{name}:{h + 1}: no header line: the first line holds numbers; "
                         "add a header naming the columns, e.g. t,a_t,a_n")
    cols = _find_columns(names, columns, name)

    body, body_text = lines[h + 1:], text[offset + len(lines[h]) + 1:]
    if delimiter is None:
        nfields = np.fromiter(map(len, map(str.split, body)), np.int64, len(body))
    else:
        nfields = np.fromiter(map(str.count, body, repeat(delimiter)), np.int64, len(body)) + 1
    for i in np.flatnonzero(nfields == 1):  # a blank line gives 1 field with a delimiter
        if not body[i].strip():
            nfields[i] = 0
    keep = nfields > 0
    comments = "#" in body_text
    if comments:
        keep &= ~np.fromiter((s.lstrip().startswith("#") for s in body), bool, len(body))
    bad = np.flatnonzero(keep & (nfields != len(names)))
    if bad.size:
        i = bad[0]
        raise InputError(f"{name}:{h + 2 + i}: {nfields[i]} fields, expected {len(names)} "
                         f"({_listing(names)})")
    rows = np.flatnonzero(keep)
    if rows.size == 0:
        raise InputError(f"{name}: no data rows")
    if comments:  # blank lines do not disturb the fast pass, comment lines do
        body_text = "\n".join(body[i] for i in rows)
    return _Table(name, delimiter, names, cols, body, rows, rows + h + 2, body_text)


# ----------------------------------------------------------------------------- columnar reader

#: Whether a plain delimited table is read by pyarrow's CSV reader when pyarrow is installed
#: (the ``fast`` extra). False reads every file with the careful reader above.
USE_COLUMNAR = True
#: Bytes read to find the header line before the columnar reader takes the file.
HEAD_BYTES = 1 << 16
#: Smaller files go to the careful reader unless pyarrow is loaded already: importing it
#: (0.1-0.3 s) costs more than the careful reader takes for them (about 0.03 s a MB).
COLUMNAR_MIN_BYTES = 8 << 20
_LINE = re.compile(rb"[^\r\n]*(?:\r\n|\r|\n)")


def _worth_columnar(path: Path) -> bool:
    """Whether the columnar reader pays for ``path``: pyarrow loaded, or a big file."""
    if "pyarrow.csv" in sys.modules:
        return True
    try:
        return path.stat().st_size >= COLUMNAR_MIN_BYTES
    except OSError:
        return False


def _columnar_csv():
    """``pyarrow.csv``, or None when pyarrow is not installed."""
    try:
        import pyarrow.csv
    except ImportError:
        return None
    return pyarrow.csv


def _plain_header(path: Path, name: str, columns: str | Sequence[str] | None
                  ) -> tuple[int, str, list[str], dict[str, int | None], int] | None:
    """The header of a plain delimited file, for the columnar reader: (its line index, the
    delimiter, the column names, the used columns, the byte offset of the first data line);
    None for anything else (a phone format, no header in :data:`HEAD_BYTES`, whitespace
    delimited, ...), which the careful reader then reads."""
    try:
        with path.open("rb") as fh:
            head = fh.read(HEAD_BYTES)
    except OSError:
        return None
    if b"\0" in head:
        return None
    h, body = 0, 0
    for h, m in enumerate(_LINE.finditer(head)):
        try:
            line = m.group(0).decode("utf-8-sig" if h == 0 else "utf-8")
        except UnicodeDecodeError:
            return None
        body = m.end()
        if line.strip() and not line.lstrip().startswith("#"):
            break
    else:
        return None                      # no complete header line in the head
    header = line.strip()
    delimiter = sniff_delimiter(header)
    if delimiter is None:
        return None
    try:
        if columns is None and sniff_format(header, name) is not None:
            return None                  # a phone format: kinds.read_xyz reads it
        names = _split_header(header, delimiter)
        if all(_is_number(f) for f in names):
            return None
        cols = _find_columns(names, columns, name)
    except InputError:
        return None
    return h, delimiter, names, cols, body


def _csv_options(h: int, delimiter: str, keys: list[str], want: list[str],
                 block_size: int | None = None, threads: bool = False) -> dict[str, Any]:
    """pyarrow's CSV options for a plain file: the data from line ``h + 1`` on, split exactly
    at ``delimiter`` (no quoting), the columns ``want`` of ``keys`` as doubles, no nulls;
    with ``block_size``, in blocks of that many bytes parsed on one thread (``threads``:
    parsed ahead on pyarrow's threads)."""
    import pyarrow
    import pyarrow.csv as csv
    read = {"skip_rows": h + 1, "column_names": keys}
    if block_size:
        read.update(block_size=block_size, use_threads=threads)
    return {
        "read_options": csv.ReadOptions(**read),
        "parse_options": csv.ParseOptions(delimiter=delimiter, quote_char=False,
                                          double_quote=False, escape_char=False,
                                          newlines_in_values=False, ignore_empty_lines=False),
        "convert_options": csv.ConvertOptions(
            column_types={k: pyarrow.float64() for k in want}, include_columns=want,
            null_values=[], strings_can_be_null=False, quoted_strings_can_be_null=False)}


def _columnar_table(path: Path, name: str,
                    columns: str | Sequence[str] | None) -> _Table | None:
    """The table of a plain delimited file read by pyarrow, or None to read it carefully.

    Tried on files of :data:`COLUMNAR_MIN_BYTES` and more (any once pyarrow is loaded).
    Plain means: the header found (by the same rules as :func:`_open_table`) in the first
    :data:`HEAD_BYTES`, a delimiter (not whitespace), no phone format, every data line a row of
    numbers in the used columns, no blank or comment line among them, every value finite. Any
    doubt gives None, and the careful reader then reads the file (and names the bad line, so
    the messages are the careful reader's). pyarrow splits exactly at the delimiter (quoting
    off) and parses correctly rounded doubles, so the values are the careful reader's bit for
    bit (``tests/test_readers.py`` checks both).
    """
    csv = _columnar_csv() if USE_COLUMNAR and _worth_columnar(path) else None
    if csv is None:
        return None
    import pyarrow
    plain = _plain_header(path, name, columns)
    if plain is None:
        return None
    h, delimiter, names, cols, body = plain
    used = [i for i in cols.values() if i is not None]
    source: Any = str(path)
    if len(set(used)) < len(names):
        # unread columns are not parsed: check the whole file the way _read_text does
        try:
            raw = path.read_bytes()
        except OSError:
            return None
        if b"\0" in raw or raw.find(b"#", body) >= 0:
            return None
        if not raw.isascii():
            try:
                raw.decode("utf-8")
            except UnicodeDecodeError:
                return None
        source = pyarrow.BufferReader(raw)
    keys = [f"c{j}" for j in range(len(names))]
    want = [keys[j] for j in sorted(set(used))]
    try:
        table = csv.read_csv(source, **_csv_options(h, delimiter, keys, want))
    except (pyarrow.ArrowException, OSError, ValueError):
        return None                      # ragged, not a number, empty field, ...
    values = _columns(table, [keys[j] for j in used])
    del table
    pyarrow.default_memory_pool().release_unused()   # the table's memory back to the system
    if values is None:
        return None
    if not np.isfinite(values.sum(axis=0)).all() and not np.isfinite(values).all():
        return None                      # the careful reader names the line
    n = len(values)
    rows = np.arange(n)
    return _Table(name, delimiter, names, cols, [], rows, rows + h + 2, "", values)


def _columns(table, keys: list[str]) -> np.ndarray | None:
    """The columns ``keys`` of a pyarrow table as one float array (n, len(keys)), each column
    contiguous; None when the table has no rows or a null."""
    if table.num_rows == 0:
        return None
    values = np.empty((table.num_rows, len(keys)), order="F")
    for c, key in enumerate(keys):
        column = table.column(key)
        if column.null_count:
            return None
        pos = 0
        for chunk in column.chunks:
            values[pos:pos + len(chunk), c] = _doubles(chunk)
            pos += len(chunk)
    return values


def _doubles(chunk) -> np.ndarray:
    """A pyarrow array of doubles without nulls as a numpy view of its data buffer (no copy,
    and without ``to_numpy``, whose first call imports pandas: a quarter second)."""
    import pyarrow
    if chunk.type != pyarrow.float64() or chunk.null_count:
        return chunk.to_numpy(zero_copy_only=False)
    return np.frombuffer(chunk.buffers()[1], np.float64, count=len(chunk),
                         offset=chunk.offset * 8)


# ----------------------------------------------------------------------------- block by block

#: Bytes of a plain file parsed at a time by :class:`BlockReader` (about 70 000 rows of 3
#: columns), on one thread: pyarrow reads blocks ahead, and holds more of them the larger
#: they are (at 16 MB, 0.6 GB on a 10-hour file; at 2 MB, 0.1 GB).
STREAM_BLOCK_BYTES = 2 << 20

#: A file whose used columns take at most this many bytes as doubles (about 5.6 M rows of
#: 3 columns, three hours at 500 Hz) is kept in memory by :func:`open_blocks`'s check, so
#: that :meth:`BlockReader.blocks` does not parse it a second time; a longer one is read
#: again, block by block.
STREAM_KEEP_BYTES = 128 << 20


@dataclass
class BlockReader:
    """A plain delimited file read a block of rows at a time: the samples
    :func:`read_recording` gives, never all in memory at once (see :func:`open_blocks`).

    Attributes
    ----------
    head : Recording
        The first rows, with the ``meta`` :func:`read_recording` gives the whole file, and
        the whole file's ``sample_rate``.
    rows : int
        The number of samples.
    """

    head: Recording
    rows: int
    _path: Path = dc_field(repr=False)
    _table: _Table = dc_field(repr=False)
    _csv: dict[str, Any] = dc_field(repr=False)
    _keys: list[str] = dc_field(repr=False)
    _fmt: str = dc_field(repr=False)
    _cal: dict[str, Any] | None = dc_field(repr=False)
    _t_scale: float | None = dc_field(repr=False)
    _kept: list[np.ndarray] | None = dc_field(default=None, repr=False)

    @property
    def sample_rate(self) -> float:
        """The nominal rate (Hz): the one given, else 1/median(step) over the whole file."""
        return self.head.sample_rate

    def blocks(self) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(t, a_t, a_n) of each block in file order: from the blocks kept by the check (read
        only), else read from the file again at each call."""
        start = 0
        kept = self._kept
        for values in kept if kept is not None else _value_blocks(self._path, self._csv,
                                                                   self._keys):
            a_t, a_n = FORMATS[self._fmt].convert(self._table, values, self._cal)
            if self._t_scale is None:
                t = (start + np.arange(len(values))) / self.sample_rate
            else:
                t = _stamps(values, self._t_scale)
            start += len(values)
            yield np.ascontiguousarray(t), np.ascontiguousarray(a_t), np.ascontiguousarray(a_n)


def _stamps(values: np.ndarray, t_scale: float) -> np.ndarray:
    """The time column (first of ``values``) in seconds, as :func:`_recording` has it."""
    return values[:, 0] * t_scale if t_scale != 1.0 else values[:, 0]


def _value_blocks(path: Path, options: dict[str, Any], keys: list[str]) -> Iterator[np.ndarray]:
    """The columns ``keys`` of a plain file as (rows, len(keys)) arrays, block by block."""
    import pyarrow
    import pyarrow.csv as csv
    pool = pyarrow.default_memory_pool()
    for batch in csv.open_csv(str(path), **options):
        if not batch.num_rows:
            continue
        values = _columns(pyarrow.Table.from_batches([batch]), keys)     # no copy of batch
        if values is None:
            raise ValueError("a null value")
        del batch
        pool.release_unused()       # the pool keeps what it parsed in, block after block
        yield values


def open_blocks(path: str | Path, *, rate: float | None = None,
                columns: str | Sequence[str] | None = None,
                calibration: str | Path | Mapping[str, Any] | None = None,
                fmt: str | None = None, g: float = STANDARD_GRAVITY) -> BlockReader | None:
    """A :class:`BlockReader` of a plain delimited file, or None where the file is to be read
    whole by :func:`read_recording` (which then gives its repairs and messages).

    Plain: what the columnar reader reads (:func:`_columnar_table`: a header, a delimiter,
    numbers in every row), every column used, every value finite, time stamps that strictly
    increase (nothing for :func:`~pendulum_id.io.timing.repair_time` to repair), and a
    normal axis the right way up for specific force (more than half of a_n above -g/2, so
    :func:`~pendulum_id.io.kinds.orient_normal` leaves it). The file is read once here to
    check it and find the rate (1/median of the steps, as :func:`read_recording`); each
    :meth:`BlockReader.blocks` reads it again. The parameters are :func:`read_recording`'s.
    """
    path = Path(path)
    name = str(path)
    if not USE_COLUMNAR or _columnar_csv() is None or (fmt is not None and fmt not in FORMATS):
        return None
    if rate is not None:
        rate = check_rate("rate", rate)
    cal = None
    if calibration is not None:
        if fmt == "text":
            return None
        cal, fmt = load_calibration(calibration), "counts"
    if not path.is_file() or _is_npz(path) or _is_parquet(path) or _is_zip(path):
        return None
    plain = _plain_header(path, name, columns)
    if plain is None:
        return None
    h, delimiter, names, cols, _ = plain
    used = [i for i in cols.values() if i is not None]
    if len(set(used)) < len(names) or (cols["t"] is None and rate is None):
        return None
    import pyarrow
    keys = [f"c{j}" for j in range(len(names))]
    want = [keys[j] for j in sorted(set(used))]
    options = _csv_options(h, delimiter, keys, want, STREAM_BLOCK_BYTES)
    ahead = _csv_options(h, delimiter, keys, want, STREAM_BLOCK_BYTES, threads=True)
    keys = [keys[j] for j in used]
    try:
        t_scale = time_scale(names[cols["t"]], name) if cols["t"] is not None else None
    except InputError:
        return None                      # read_recording names the unit
    table = _Table(name, delimiter, names, cols, [], np.arange(0), np.arange(0), "")
    n, above, last = 0, 0, -math.inf
    steps = StepMedian()
    head = None
    kept: list[np.ndarray] | None = []
    kept_bytes = 0
    try:
        for values in _value_blocks(path, ahead, keys):
            if not np.isfinite(values).all():
                return None
            kept_bytes += values.nbytes
            if kept is not None and kept_bytes <= STREAM_KEEP_BYTES:
                values.flags.writeable = False       # handed out again by blocks()
                kept.append(values)
            else:
                kept = None
            if head is None:
                head = values[:HEAD_ROWS].copy()
                if fmt is None:
                    fmt = next(f for f, form in FORMATS.items() if form.is_format(table, head))
            table.linenos = n + h + 2 + np.arange(len(values))   # plain: no blank lines
            _, a_n = FORMATS[fmt].convert(table, values, cal)
            above += int(np.count_nonzero(a_n > -0.5 * g))
            if t_scale is not None:
                t = _stamps(values, t_scale)
                step = np.diff(t, prepend=last) if n else np.diff(t)
                if not (step > 0).all():
                    return None          # repair_time's work: the careful path
                if rate is None:
                    steps.add(step)
                last = float(t[-1])
            n += len(values)
    except (pyarrow.ArrowException, OSError, ValueError, InputError):
        return None                      # the careful reader names what and where
    if head is None or n < 2 or above < n // 2 + 1:
        return None                      # no rows, or a_n inverted (or at the edge of it)
    if rate is None:
        rate = 1.0 / steps.value()
    meta = {
        "source": name,
        "format": fmt,
        "columns": {role: None if i is None else names[i] for role, i in cols.items()},
        "delimiter": delimiter,
        "calibration": (cal or default_calibration()) if fmt == "counts" else None,
        "timing": {"repeated_stamps": 0, "out_of_order": 0},
    }
    a_t, a_n = FORMATS[fmt].convert(table, head, cal)
    t = np.arange(len(head)) / rate if t_scale is None else _stamps(head, t_scale)
    return BlockReader(Recording(t, a_t, a_n, rate, meta), n, path, table, options, keys, fmt,
                       cal, t_scale, kept)


# ----------------------------------------------------------------------------- binary tables

def _is_parquet(path: Path) -> bool:
    """Whether ``path`` is a Parquet file (its magic ``PAR1``)."""
    return _starts_with(path, b"PAR1")


def _is_npz(path: Path) -> bool:
    """Whether ``path`` is a NumPy ``.npz`` archive: a zip of ``.npy`` members only."""
    if not path.is_file() or not _is_zip(path):
        return False
    try:
        with zipfile.ZipFile(path) as zf:
            members = zf.namelist()
    except (zipfile.BadZipFile, OSError):
        return False
    return bool(members) and all(m.endswith(".npy") for m in members)


def _binary_table(name: str, names: list[str], column: Callable[[str], np.ndarray],
                  columns: str | Sequence[str] | None) -> _Table:
    """The table of a file whose columns are arrays by name (Parquet, ``.npz``).

    The messages name a row by its number from 1 (``rec.npz:13: field 'a_n': ...``), where a
    text file has its line number.
    """
    cols = _find_columns(names, columns, name)
    used = [i for i in cols.values() if i is not None]
    arrays = []
    for j in used:
        a = column(names[j])
        label = shorten(names[j], 40)
        if a.ndim != 1:
            raise InputError(f"{name}: field {label}: {a.ndim}-D, expected one value per row")
        if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
            raise InputError(f"{name}: field {label}: {a.dtype} values, not numbers")
        if arrays and len(a) != len(arrays[0]):
            raise InputError(f"{name}: field {label}: {len(a)} rows, the other columns "
                             f"{len(arrays[0])}")
        arrays.append(a)
    n = len(arrays[0])
    if n == 0:
        raise InputError(f"{name}: no data rows")
    values = np.empty((n, len(used)), order="F")
    for c, a in enumerate(arrays):
        values[:, c] = a
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = (int(x[0]) for x in np.nonzero(bad))
        raise InputError(f"{name}:{r + 1}: field {shorten(names[used[c]], 40)}: not a "
                         f"finite number ({float(values[r, c])!r})")
    rows = np.arange(n)
    return _Table(name, None, names, cols, [], rows, rows + 1, "", values, binary=True)


def _read_parquet(path: Path, name: str, columns: str | Sequence[str] | None) -> _Table:
    """A Parquet file: numeric columns by name (pyarrow, the ``fast`` extra)."""
    try:
        import pyarrow.parquet
    except ImportError:
        raise InputError(f"{name}: reading Parquet needs pyarrow: "
                         "pip install 'pendulum-id[fast]'") from None
    import pyarrow
    try:
        pf = pyarrow.parquet.ParquetFile(path)
        names = list(pf.schema_arrow.names)
    except (pyarrow.ArrowException, OSError, ValueError) as e:
        raise InputError(f"{name}: not a readable Parquet file ({shorten(str(e), 60)})") \
            from None

    def column(col: str) -> np.ndarray:
        try:
            data = pf.read(columns=[col]).column(0)
        except (pyarrow.ArrowException, OSError, ValueError) as e:
            raise InputError(f"{name}: field {shorten(col, 40)}: cannot read "
                             f"({shorten(str(e), 60)})") from None
        if data.null_count:
            row = int(np.flatnonzero(data.is_null().to_numpy(zero_copy_only=False))[0])
            raise InputError(f"{name}:{row + 1}: field {shorten(col, 40)}: missing value")
        if not (pyarrow.types.is_integer(data.type) or pyarrow.types.is_floating(data.type)):
            raise InputError(f"{name}: field {shorten(col, 40)}: {data.type} values, "
                             "not numbers")
        return data.to_numpy()

    return _binary_table(name, names, column, columns)


def _read_npz(path: Path, name: str, columns: str | Sequence[str] | None) -> _Table:
    """A NumPy ``.npz`` archive: one 1-D numeric array per column, by name."""
    try:
        npz = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise InputError(f"{name}: not a readable .npz archive ({shorten(str(e), 60)})") \
            from None

    def column(col: str) -> np.ndarray:
        try:
            return np.asarray(npz[col])
        except (OSError, ValueError, zipfile.BadZipFile) as e:
            raise InputError(f"{name}: field {shorten(col, 40)}: cannot read "
                             f"({shorten(str(e), 60)})") from None

    with npz:
        return _binary_table(name, list(npz.files), column, columns)


# ----------------------------------------------------------------------------- calibration

def default_calibration() -> dict[str, Any]:
    """The ADIS16006 data-sheet calibration: 2048 counts at 0 g, 256 counts per g."""
    axis = {"offset": ADIS_ZERO_COUNT, "counts_per_g": ADIS_COUNTS_PER_G}
    return {"t": dict(axis), "n": dict(axis), "g": STANDARD_GRAVITY}


#: The smallest counts per g a calibration may give (an ADC with fewer is no accelerometer).
MIN_COUNTS_PER_G = 1.0
#: The largest count offset (and g) a calibration may give.
MAX_CAL_VALUE = 1e6


def _cal_number(value: object, key: str, name: str, positive: bool) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    try:
        v = float(value) if ok else math.nan
    except OverflowError:           # an integer of hundreds of digits
        v = math.inf
    if not ok or (math.isfinite(v) and positive and v <= 0) or math.isnan(v):
        kind = "a positive number" if positive else "a finite number"
        raise InputError(f"{name}: {key} must be {kind}, got {shorten(value, 30)}")
    if not abs(v) <= MAX_CAL_VALUE:
        raise InputError(f"{name}: {key} must be at most {MAX_CAL_VALUE:g} in size, "
                         f"got {shorten(value, 30)}")
    if key.endswith("counts_per_g") and v < MIN_COUNTS_PER_G:
        raise InputError(f"{name}: {key} must be at least {MIN_COUNTS_PER_G:g} count per g, "
                         f"got {v:g}")
    return v


def load_calibration(calibration: str | Path | Mapping[str, Any]) -> dict[str, Any]:
    """Read and check a counts calibration.

    Parameters
    ----------
    calibration : str, Path or mapping
        A TOML or JSON file (chosen by the suffix ``.toml``/``.json``, else by the content),
        or the mapping itself: ``{"t": {"offset": 2050.0, "counts_per_g": 255.0},
        "n": {...}, "g": 9.81}``. ``x``/``y`` are accepted for ``t``/``n``; every key is
        optional and defaults to :func:`default_calibration`.

    Returns
    -------
    dict
        ``{"t": {"offset", "counts_per_g"}, "n": {...}, "g"}`` with float values.

    Raises
    ------
    InputError
        Unreadable or malformed file, unknown key, non-numeric value, scale or g <= 0.
    """
    if isinstance(calibration, Mapping):
        name, data = "calibration", calibration
    else:
        path = Path(calibration)
        name = str(calibration)
        text = _read_text(path, name)
        as_json = (path.suffix.lower() == ".json"
                   or (path.suffix.lower() != ".toml" and text.lstrip().startswith("{")))
        try:
            data = json.loads(text) if as_json else tomllib.loads(text)
        except json.JSONDecodeError as e:
            raise InputError(f"{name}:{e.lineno}: invalid JSON: {e.msg}") from None
        except tomllib.TOMLDecodeError as e:
            raise InputError(f"{name}: invalid TOML: {shorten(str(e), 120)}") from None
        except RecursionError:
            raise InputError(f"{name}: nested too deeply to be a calibration") from None
        except ValueError as e:     # an integer of more than 4300 digits
            raise InputError(f"{name}: invalid {'JSON' if as_json else 'TOML'}: "
                             f"{shorten(str(e), 80)}") from None
        if not isinstance(data, dict):
            raise InputError(f"{name}: expected a table of axes t, n (or x, y) and g")
    cal = default_calibration()
    seen: dict[str, str] = {}
    for key, value in data.items():
        axis = {"t": "t", "x": "t", "n": "n", "y": "n"}.get(key)
        if key == "g":
            cal["g"] = _cal_number(value, "g", name, positive=True)
            continue
        if axis is None:
            raise InputError(f"{name}: unknown key {key!r} (allowed: t, n, x, y, g)")
        if axis in seen:
            raise InputError(f"{name}: both {seen[axis]!r} and {key!r} given for axis {axis}")
        seen[axis] = key
        if not isinstance(value, Mapping):
            raise InputError(f"{name}: {key} must be a table with offset and counts_per_g")
        for field, v in value.items():
            if field not in ("offset", "counts_per_g"):
                raise InputError(f"{name}: unknown key '{key}.{field}' "
                                 "(allowed: offset, counts_per_g)")
            cal[axis][field] = _cal_number(v, f"{key}.{field}", name,
                                           positive=field == "counts_per_g")
    return cal


# ----------------------------------------------------------------------------- formats

def _is_text(table: _Table, head: np.ndarray) -> bool:
    """Any table with the columns found: accelerations in m/s^2 (the fallback)."""
    return True


def _is_counts(table: _Table, head: np.ndarray) -> bool:
    """Header names x and y, and every head value of them an integer in 0..4095."""
    names = tuple(_normalize(table.names[table.cols[role]]) for role in ("a_t", "a_n"))
    return names == ("x", "y") and _bad_counts(head[:, -2:]).size == 0


def _bad_counts(counts: np.ndarray) -> np.ndarray:
    """Indices (flat) of values that are not integers in 0..4095."""
    ok = (counts == np.round(counts)) & (counts >= 0) & (counts <= ADIS_MAX_COUNT)
    return np.flatnonzero(~ok)


def _convert_text(table: _Table, values: np.ndarray,
                  cal: dict[str, Any] | None) -> tuple[np.ndarray, np.ndarray]:
    """Accelerations in the unit the header names (m/s^2 when it names none)."""
    out = []
    for role, column in (("a_t", values[:, -2]), ("a_n", values[:, -1])):
        scale = acceleration_scale(table.names[table.cols[role]], table.name)
        out.append(column * scale if scale != 1.0 else column)
    return out[0], out[1]


def _convert_counts(table: _Table, values: np.ndarray,
                    cal: dict[str, Any] | None) -> tuple[np.ndarray, np.ndarray]:
    """Counts checked to be 12-bit integers, then converted with the calibration."""
    cal = cal or default_calibration()
    out = []
    for role, axis, counts in zip(("a_t", "a_n"), ("t", "n"), (values[:, -2], values[:, -1])):
        bad = _bad_counts(counts)
        if bad.size:
            i = bad[0]
            value = np.format_float_positional(counts[i], trim="-")
            raise InputError(f"{table.name}:{table.linenos[i]}: field "
                             f"{table.names[table.cols[role]]!r}: {value} is not a "
                             f"12-bit count (an integer 0..{ADIS_MAX_COUNT})")
        out.append(counts_to_acceleration(counts, cal[axis]["offset"], cal[axis]["counts_per_g"],
                                          cal["g"]))
    return out[0], out[1]


@dataclass(frozen=True)
class _Format:
    """A format: its check on the header and first rows, and its conversion to m/s^2."""

    is_format: Callable[[_Table, np.ndarray], bool]
    convert: Callable[[_Table, np.ndarray, dict[str, Any] | None], tuple[np.ndarray, np.ndarray]]


#: The formats, in the order they are tried when none is forced.
FORMATS: dict[str, _Format] = {
    "counts": _Format(_is_counts, _convert_counts),
    "text": _Format(_is_text, _convert_text),
}


#: Three-axis phone / IMU formats, detected on the header before :data:`FORMATS` (see
#: :mod:`kinds`): phyphox CSV exports ("Time (s)", "Linear Acceleration x (m/s^2)",
#: "Acceleration x (m/s^2)", "Gyroscope x (rad/s)") and MetaMotion / mbient CSV
#: ("elapsed (s)", "x-axis (g)", ...). They set ``meta["kind"]``, ``meta["xyz"]``.
XYZ_FORMATS = ("phyphox", "mbient")


# ----------------------------------------------------------------------------- entry point

def read_recording(path: str | Path, *, rate: float | None = None,
                   columns: str | Sequence[str] | None = None,
                   calibration: str | Path | Mapping[str, Any] | None = None,
                   fmt: str | None = None) -> Recording:
    """Read a recording file (text in m/s^2 or raw ADIS16006 counts).

    Parameters
    ----------
    path : str or Path
        The file: a delimited text table, a phone export, or a binary table whose columns
        are named arrays (Parquet, which needs pyarrow; NumPy ``.npz``). Messages name it as
        given.
    rate : float, optional
        Sample rate (Hz). Required when the file has no time column (t = arange(n)/rate);
        with a time column it overrides 1/median(diff(t)) as the nominal rate.
    columns : str or sequence of str, optional
        Column names to use instead of the aliases, "time,tangential,normal" or a sequence of
        3 names, or 2 names (tangential, normal) for no time column. Case-insensitive; units
        in parentheses or brackets are ignored.
    calibration : str, Path or mapping, optional
        Counts calibration (see :func:`load_calibration`). Giving one means the file holds
        counts.
    fmt : {"text", "counts"}, optional
        Force a format; None detects it (see :data:`FORMATS`).

    Returns
    -------
    Recording
        With ``meta``: ``source``, ``format``, ``columns`` (role -> header name, ``t`` None
        without a time column), ``delimiter`` (``","``, ``";"``, ``"\\t"`` or ``" "`` for
        whitespace, None for a binary table) and ``calibration`` (the dict used for counts,
        else None).

    Raises
    ------
    InputError
        The file cannot be read or parsed, a column is missing, time does not increase,
        a count is out of range, ``fmt`` is unknown or the calibration is bad.
    ParameterError
        ``rate`` is not a positive number.
    """
    name = str(path)
    if fmt is not None and fmt not in FORMATS and fmt not in XYZ_FORMATS:
        raise InputError(f"{name}: unknown format {fmt!r} (known: "
                         f"{', '.join(tuple(FORMATS) + XYZ_FORMATS)})")
    if rate is not None:
        rate = check_rate("rate", rate)
    cal = None
    if calibration is not None:
        if fmt == "text":
            raise InputError(f"{name}: a calibration applies to raw counts, not to fmt='text'")
        cal, fmt = load_calibration(calibration), "counts"

    pauses, table = None, None
    binary = (_read_npz if _is_npz(Path(path))
              else _read_parquet if _is_parquet(Path(path)) else None)
    if binary is not None:
        if fmt in XYZ_FORMATS:
            raise InputError(f"{name}: not a {fmt} file (a binary table)")
        table = binary(Path(path), name, columns)
    elif Path(path).is_dir() or _is_zip(Path(path)):
        text, name, pauses = _read_export(Path(path), name)
        path = Path(name.split("!")[0])
    else:
        if fmt not in XYZ_FORMATS:
            table = _columnar_table(Path(path), name, columns)
        if table is None:
            text = _read_text(Path(path), name)
    if table is None:
        table = _careful_table(text, name, path, columns, fmt, cal, pauses)
        if isinstance(table, Recording):
            if rate is not None:
                table.sample_rate = rate
            return table
    return _recording(table, name, rate, fmt, cal)


def _careful_table(text: str, name: str, path: str | Path,
                   columns: str | Sequence[str] | None, fmt: str | None,
                   cal: dict[str, Any] | None, pauses: list[float] | None) -> _Table | Recording:
    """The table of a text file read by the careful reader, or the Recording of a phone
    format."""
    if fmt in (None, "phyphox", "mbient") and cal is None and columns is None:
        head = next((ln for ln in text.split("\n")
                     if ln.strip() and not ln.lstrip().startswith("#")), "")
        info = sniff_format(head, name)
        if info is not None and fmt in (None, info["format"]):
            return read_xyz(text, name, info, Path(path), pauses=pauses)
        if fmt is not None:
            raise InputError(f"{name}: not a {fmt} file (header: {head.strip()[:80]})")
    return _open_table(text, name, columns)


def _recording(table: _Table, name: str, rate: float | None, fmt: str | None,
               cal: dict[str, Any] | None) -> Recording:
    """The Recording of a table: the format detected, the values converted, the time
    repaired."""
    if table.cols["t"] is None and rate is None:
        raise InputError(f"{name} has no time column: give --rate HZ")
    if fmt is None:
        head = table.parse(HEAD_ROWS)
        fmt = next(f for f, form in FORMATS.items() if form.is_format(table, head))
    values = table.parse()
    a_t, a_n = FORMATS[fmt].convert(table, values, cal)

    timing = {"repeated_stamps": 0, "out_of_order": 0}
    if table.cols["t"] is None:
        t = np.arange(len(values)) / rate
    else:
        if len(values) < 2 and rate is None:
            raise InputError(f"{name}: only one data row: give --rate HZ")
        t_scale = time_scale(table.names[table.cols["t"]], name)
        stamps = _stamps(values, t_scale)
        t, keep, timing = repair_time(stamps, name, table.linenos)
        if not keep.all():
            a_t, a_n = a_t[keep], a_n[keep]
        if rate is None:
            rate = 1.0 / float(np.median(np.diff(t)))
    meta = {
        "source": name,
        "format": fmt,
        "columns": {role: None if i is None else table.names[i] for role, i in table.cols.items()},
        "delimiter": None if table.binary else table.delimiter or " ",
        "calibration": (cal or default_calibration()) if fmt == "counts" else None,
        "timing": timing,
    }
    return Recording(t, a_t, a_n, rate, meta)
