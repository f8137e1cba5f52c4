"""Reading and checking the CSV tables of SPEC §5: dialect, header, columns and cells.

A table is read completely (:func:`read_table`) before any value is used; every refusal is a
:class:`DataError` naming the file, the line (as a text editor counts it: blank and comment
lines included) and the column.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import math
import re
import unicodedata
import warnings
from pathlib import Path
from typing import Optional

import numpy as np

from drilljax.inputs import regular_file_problem

# Column aliases: a name a file may use in place of a known one, and the factor to it.
ALIASES = {"omega_rpm": ("omega_rad_s", 2.0 * math.pi / 60.0)}
DELIMITERS = (",", ";", "\t")
# No cell of a lab file holds a magnitude beyond this in its column's unit (a time stamp in
# epoch seconds is 1.7e9, a sieve size in µm at most 1.25e5): larger is a corrupted cell or a
# program's overflow, refused before it can overflow a sum (1e308 WOB gave a slope of -inf).
MAGNITUDE_MAX = 1e15
# Bounds of single columns, by name in any loader (SI, or the unit the name gives): a larger
# magnitude is beyond what the column can hold physically: (limit, unit, what it is beyond).
COLUMN_MAX = {
    "wob_n": (1e7, "N", "any weight on bit (field WOB stays below ~0.5 MN)"),
    "applied_weight_n": (1e7, "N", "any weight on bit (field WOB stays below ~0.5 MN)"),
    "weight_n": (1e7, "N", "any weight a rig hangs on its head"),
    "tob_nm": (1e6, "N m", "any torque on bit (a top drive gives below ~0.1 MN m)"),
    "mesh_um": (1e6, "µm", "any test sieve (the coarsest standard sieve is 125 mm = 125000 µm)"),
    "retained_g": (1e6, "g", "any sieved portion (1 t)"),
}
# What a DAQ writes in a header or a units row, normalised (:func:`normalise_column_name`): a unit as
# it is spelt in a column name's suffix. Keys are units written with '/' as '_' and without spaces,
# dots and middle dots ("N m" -> "nm", "rad/s" -> "rad_s"); "" is a unitless column ("-").
UNIT_SPELLINGS = {
    "s": "s", "sec": "s", "secs": "s", "ms": "ms", "min": "min", "h": "h", "hz": "hz", "khz": "khz",
    "n": "n", "kn": "kn", "lbf": "lbf", "klbf": "klbf", "nm": "nm", "knm": "knm", "ftlbf": "ftlbf",
    "rad_s": "rad_s", "rpm": "rpm", "rev_min": "rpm", "1_min": "rpm", "m": "m", "mm": "mm", "um": "um",
    "cm": "cm", "in": "in", "ft": "ft", "m_s": "m_s", "mm_s": "mm_s", "m_h": "m_h", "ft_h": "ft_h",
    "mm_rev": "mm", "a": "a", "ma": "ma", "v": "v", "psi": "psi", "bar": "bar", "pa": "pa", "kpa": "kpa",
    "mpa": "mpa", "gpm": "gpm", "l_min": "l_min", "g": "g", "kg": "kg", "deg": "deg", "rad": "rad",
    "%": "pct", "pct": "pct", "-": "", "1": "",
}
# Names a DAQ commonly gives a known column, after normalisation and without their unit (``RPM``
# alone is the speed in rpm).
_SYNONYMS = {"rpm": "omega_rpm", "speed_rpm": "omega_rpm", "rotary_speed_rpm": "omega_rpm",
             "weight_on_bit_n": "wob_n", "torque_on_bit_nm": "tob_nm", "torque_nm": "tob_nm",
             "current_a": "motor_current_a", "t_s": "time_s", "time": "time_s", "t": "time_s"}
# Unicode categories refused in text cells: controls (NUL, ESC, DEL...), invisible format
# characters (zero-width space, BOM), surrogates, line and paragraph separators. They would be
# carried into regression.json and fit.json, and make ids that look alike yet differ.
_HIDDEN_CATEGORIES = ("Cc", "Cf", "Cs", "Zl", "Zp")


class DataWarning(UserWarning):
    """A data file was accepted with something ignored (extra columns), named in the message."""


class DataError(ValueError):
    """A data file was refused. ``file``, ``line`` (1-based, header = 1) and ``column`` locate it."""

    def __init__(self, message: str, *, file=None, line: Optional[int] = None, column: Optional[str] = None):
        self.file = None if file is None else Path(file)
        self.line = line
        self.column = column
        self.reason = message
        where = [str(self.file) if self.file is not None else "<data>"]
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{', '.join(where)}: {message}")


@dataclasses.dataclass(frozen=True)
class Table:
    """A CSV read as strings (:func:`read_table`), with the editor line number of every data row.

    Columns are addressed by their drilljax name (an alias's values come converted); rows
    by their 0-based index among the data rows. :meth:`error` builds the
    :class:`DataError` of a cell, a column (``row=None``: the header line) or the file.
    """

    path: Path
    header: tuple
    header_line: int
    cells: dict  # column -> list[str] (stripped)
    lines: np.ndarray  # int, one per data row
    file_names: dict = dataclasses.field(default_factory=dict)  # column -> its name in the file (aliases)
    factors: dict = dataclasses.field(default_factory=dict)  # column -> factor from the file's unit

    @property
    def n_rows(self) -> int:
        return len(self.lines)

    def error(self, message, row: Optional[int] = None, column: Optional[str] = None) -> DataError:
        line = self.header_line if row is None else int(self.lines[row])
        return DataError(message, file=self.path, line=line, column=self.file_names.get(column, column))

    def has(self, column: str) -> bool:
        return column in self.cells

    def strings(self, column: str) -> list:
        """The column's cells as text; a cell holding a control or invisible character is refused."""
        values = self.cells[column]
        for i, text in enumerate(values):
            if not text.isprintable():  # fast path: every printable cell passes without a per-character loop
                for k, char in enumerate(text):
                    if unicodedata.category(char) in _HIDDEN_CATEGORIES:
                        name = unicodedata.name(char, "a control character")  # controls have no name
                        raise self.error(f"{text!r} holds U+{ord(char):04X} ({name}) at position {k + 1}, a "
                                         "character no text cell may hold; remove it", i, column)
        return values

    def numbers(self, column: str) -> np.ndarray:
        """The column as float64; non-numeric, empty, NaN and inf cells are refused, and so are
        magnitudes above :data:`MAGNITUDE_MAX` or, for a column of :data:`COLUMN_MAX`, its bound."""
        raw = self.cells[column]
        # Python's float() reads "1_567.0" as 1567 (digit grouping in code, not in data):
        # a cell like that is a typo or another program's format, so it is refused.
        grouped = next((i for i, text in enumerate(raw) if "_" in text), None)
        if grouped is not None:
            raise self.error(f"{raw[grouped]!r}: '_' is not part of a number here; write digits only "
                             "(e.g. 1567.0)", grouped, column)
        try:
            values = np.array(raw, dtype=np.float64)
        except ValueError:
            # Only on failure do we pay for the per-cell loop that finds the culprit.
            for i, text in enumerate(raw):
                try:
                    float(text)
                except ValueError:
                    shown = "an empty cell" if text == "" else f"non-numeric value {text!r}"
                    hint = ""
                    try:
                        float(text.replace(",", "."))
                        hint = " (a decimal comma? write 1.5, not 1,5)"
                    except ValueError:
                        pass
                    raise self.error(f"{shown}; a number is expected{hint}", i, column) from None
            raise  # pragma: no cover
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            i = int(bad[0])
            raise self.error(f"{raw[i]!r} is not a finite number (NaN/inf are refused)", i, column)
        huge = np.flatnonzero(np.abs(values) > MAGNITUDE_MAX)
        if huge.size:
            i = int(huge[0])
            raise self.error(f"{raw[i]!r} is beyond any value a lab file holds (|value| > {MAGNITUDE_MAX:g}): a "
                             "corrupted cell or an overflow? give the measured value", i, column)
        if column in COLUMN_MAX:
            limit, unit, what = COLUMN_MAX[column]
            scaled = values * self.factors.get(column, 1.0)
            big = np.flatnonzero(np.abs(scaled) > limit)
            if big.size:
                i = int(big[0])
                raise self.error(f"{raw[i]!r} {unit} is beyond {what}: |value| > {limit:g} {unit}; a corrupted "
                                 f"cell or another unit? the column is in {unit}", i, column)
        return values * self.factors[column] if column in self.factors else values


def _is_comment(row) -> bool:
    return bool(row) and row[0].lstrip().startswith("#")


def _unit_key(text: str) -> str:
    """A unit as :data:`UNIT_SPELLINGS` keys it: lower case, micro as u, '/' as '_', no spaces or dots."""
    text = unicodedata.normalize("NFKC", text).strip().lower().replace("μ", "u").replace("µ", "u")
    text = re.sub(r"[\s.·*]+", "", text.replace("-", "") if text != "-" else text)
    return text.replace("/", "_")


def normalise_column_name(name: str) -> str:
    """A header name as drilljax would spell it: ``Time (s)`` -> ``time_s``, ``WOB [N]`` -> ``wob_n``,
    ``Omega (rad/s)`` -> ``omega_rad_s``, ``RPM`` -> ``omega_rpm``.

    Lower case; a unit in parentheses or brackets becomes the suffix (``N m`` as ``nm``, ``rad/s``
    as ``rad_s``); spaces, dashes, dots and slashes become underscores; a few common DAQ names map
    to drilljax's (:data:`_SYNONYMS`). Only used to suggest a rename: a file's columns are never
    renamed silently.
    """
    text = unicodedata.normalize("NFKC", str(name)).strip().lower()

    def unit(match) -> str:
        key = _unit_key(match.group(1))
        return "_" + UNIT_SPELLINGS.get(key, key)

    text = re.sub(r"[(\[{]([^)\]}]*)[)\]}]", unit, text)
    text = re.sub(r"[\s\-/.]+", "_", text)
    text = re.sub(r"[^0-9a-z_]", "", text)
    text = re.sub(r"_+", "_", text).strip("_")
    return _SYNONYMS.get(text, text)


def _match_score(normalised: str, target: str) -> float:
    """How well a normalised file column matches a drilljax column: 1 equal, 0.95 a bare unit word of
    it (``rpm`` for ``omega_rpm``), else difflib's ratio."""
    if normalised == target:
        return 1.0
    if normalised and target.endswith("_" + normalised) and normalised in UNIT_SPELLINGS.values():
        return 0.95
    return difflib.SequenceMatcher(None, normalised, target).ratio()


def _cell_unit(cell: str) -> Optional[str]:
    """The unit a cell spells (``N``, ``[rad/s]``, ``(N m)``), as :data:`UNIT_SPELLINGS` values, or None."""
    text = cell.strip()
    if len(text) >= 2 and text[0] + text[-1] in ("()", "[]", "{}"):
        text = text[1:-1]
    return UNIT_SPELLINGS.get(_unit_key(text)) if text else None


def _column_unit(column: str):
    """The unit a known column's name gives (``time_s`` -> ``s``), as :data:`UNIT_SPELLINGS` values; None
    when the name carries none (``test_id``)."""
    for size in (2, 1):
        parts = column.split("_")
        if len(parts) > size:
            key = "_".join(parts[-size:])
            if key in UNIT_SPELLINGS and UNIT_SPELLINGS[key]:
                return UNIT_SPELLINGS[key]
    return None


def _units_row_note(row, line: int, header, names) -> Optional[tuple]:
    """``(line, why)``: the refusal of a units row (``s,N,rad/s,m``) under the header; None if ``row`` is data.

    A units row has no numeric cell and at least half of its non-empty cells are units
    (:data:`UNIT_SPELLINGS`, bare or in brackets). drilljax reads each column's unit from its name
    (``time_s`` is in s), so the row is named, not read: a ``#`` prefix makes it a comment. A unit in it
    that differs from its column's name is named too, as the values would need converting.
    """
    cells = [c.strip() for c in row]
    filled = [c for c in cells if c]
    if not filled:
        return None
    for text in filled:
        try:
            float(text)
            return None
        except ValueError:
            pass
    units = [c for c in filled if _cell_unit(c) is not None]
    if not units or 2 * len(units) < len(filled):
        return None
    note = (f"looks like a units row ({', '.join(filled)}): prefix it with # to make it a comment; drilljax "
            "reads each column's unit from its name (time_s is in s, wob_n in N)")
    clashes = []
    for cell, name, known in zip(cells, header, names):
        stated = _cell_unit(cell)
        if known is None or not stated:
            continue
        expected = _column_unit(name if name in ALIASES else known)  # omega_rpm is in rpm
        if expected is not None and stated != expected:
            clashes.append(f"{cell!r} under {name!r}")
    if clashes:
        note += f"; convert the values where the row's unit is not the name's: {', '.join(clashes)}"
    return line, note


def _not_utf8(path: Path, err: UnicodeDecodeError) -> "DataError":
    """The refusal of a file that is not UTF-8, naming the first line (and its byte) that is not."""
    try:
        with path.open("rb") as handle:
            for number, raw in enumerate(handle, start=1):
                try:
                    raw.decode("utf-8")
                except UnicodeDecodeError as bad:
                    return DataError(f"not a UTF-8 text file: byte 0x{raw[bad.start]:02x} at byte {bad.start + 1} of "
                                     f"the line ({bad.reason}); save it as UTF-8 (or plain ASCII)",
                                     file=path, line=number)
    except OSError:
        pass
    return DataError(f"not a UTF-8 text file ({err.reason})", file=path)


def _sniff(path: Path) -> str:
    """The delimiter of ``path``: the most frequent of , ; and tab on its first content line."""
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            for line in handle:
                text = line.strip()
                if text and not text.startswith("#"):
                    counts = [text.count(d) for d in DELIMITERS]
                    return DELIMITERS[int(np.argmax(counts))] if max(counts) else ","
    except UnicodeDecodeError as err:
        raise _not_utf8(path, err) from None
    except OSError as err:
        raise DataError(f"cannot read the file: {err.strerror or err}", file=path) from None
    return ","


def read_header(path) -> tuple:
    """The stripped column names of a CSV file's first line that is neither blank nor a comment."""
    path = Path(path)
    _check_file(path, None)
    with path.open(newline="", encoding="utf-8-sig") as handle:
        for row in csv.reader(handle, delimiter=_sniff(path)):
            if row and not _is_comment(row):
                return tuple(c.strip() for c in row)
    raise DataError("empty file: no header line", file=path, line=1)


def is_series_manifest(path) -> bool:
    """True if ``path`` is a drill-off time-series manifest (it has a ``file`` column), not a summary."""
    return "file" in read_header(path)


def _check_file(path: Path, referenced_from) -> None:
    what = regular_file_problem(path)  # drilljax's one rule: a FIFO would block the reader
    if what is None:
        return
    if referenced_from is None:
        raise DataError(what, file=path)
    table, row, column = referenced_from
    raise table.error(f"{what}: {path}", row, column)


def read_table(path, columns, *, what: str, referenced_from=None, optional_required=(), either=()) -> Table:
    """Read and check a CSV whose header must hold all ``columns[0]`` (less ``optional_required``).

    Known columns are ``columns[0] + columns[1]``; others are ignored with one
    :class:`DataWarning`; an alias of :data:`ALIASES` stands for its known column.
    Accepted as lab files commonly are: ``#`` comment lines anywhere, CRLF, a UTF-8 BOM,
    a ``,``, ``;`` or tab delimiter (the most frequent on the header line).

    Args:
      path: the CSV file.
      columns: ``(required, optional)``, tuples of column names.
      what: the kind of file, as the messages name it ("drop-test manifest").
      referenced_from: ``(table, row, column)`` of the cell that named this file, where
        a missing file is reported; None: the file itself.
      optional_required: names of ``required`` that may be absent after all.
      either: requirements of the form "one of these": each a tuple of alternatives, each
        alternative a column name or a tuple of names all needed (``(("depth_of_cut_mm",),
        ("rop_mm_s", "omega_rad_s"))``).

    Every missing column and unmet ``either`` is named in one error, with the aliases accepted and,
    for each, the file's column it most likely is (``'Time (s)' -> time_s?``, by
    :func:`normalise_column_name`). A units row under the header (``s,N,rad/s,m``) is refused by its
    line, with the ``#`` prefix that makes it a comment (:func:`_units_row_note`).

    Returns:
      :class:`Table` of the known columns present; cells are checked when read from it.

    Raises:
      DataError: unreadable or empty file, empty, duplicate or missing columns, a known
        column in other letter case, a units row, no data rows, a row of another width.
    """
    path = Path(path)
    required, optional = columns
    required = tuple(c for c in required if c not in optional_required)
    _check_file(path, referenced_from)
    delimiter = _sniff(path)
    header = None
    header_line = 1
    rows, lines = [], []
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle, delimiter=delimiter)
            for row in reader:
                if not row or _is_comment(row):
                    continue  # a blank or comment line; reader.line_num keeps counting it
                if header is None:
                    header, header_line = [c.strip() for c in row], reader.line_num
                    continue
                rows.append(row)
                lines.append(reader.line_num)
    except UnicodeDecodeError as err:
        raise _not_utf8(path, err) from None
    except OSError as err:
        raise DataError(f"cannot read the file: {err.strerror or err}", file=path) from None
    except csv.Error as err:
        raise DataError(f"malformed CSV: {err}", file=path) from None
    if header is None:
        raise DataError(f"empty file: no header line; a {what} needs the columns {', '.join(required)}",
                        file=path, line=1)
    allowed = tuple(columns[0]) + tuple(optional)
    seen, ignored, file_names, factors = {}, [], {}, {}
    names = []  # each header column's name inside drilljax (None: ignored)
    for name in header:
        if name == "":
            raise DataError("empty column name in the header", file=path, line=header_line, column="")
        if name in seen:
            raise DataError("duplicate column", file=path, line=header_line, column=name)
        seen[name] = True
        known = name
        if name in ALIASES and ALIASES[name][0] in allowed:
            known, factor = ALIASES[name]
            if known in header:
                raise DataError(f"both {known!r} and its alias {name!r}; give one", file=path,
                                line=header_line, column=name)
            file_names[known], factors[known] = name, factor
        if known not in allowed:
            same = [c for c in allowed if c.lower() == known.lower()]
            if same:
                # Not an extra column but a known one misspelt: ignoring it would change the
                # result silently (a drop's weight_N, a tob_Nm).
                raise DataError(f"column names are case-sensitive: rename it {same[0]!r}", file=path,
                                line=header_line, column=name)
            ignored.append(name)
            names.append(None)
            continue
        names.append(known)
    present = {n for n in names if n is not None}
    units_note = _units_row_note(rows[0], lines[0], header, names) if rows else None
    _missing_columns(path, what, header_line, header, names, required, either, allowed, present, units_note)
    if not rows:
        raise DataError("empty file: a header but no data rows", file=path, line=header_line)
    if units_note is not None:
        raise DataError(units_note[1], file=path, line=units_note[0])
    width = len(header)
    for row, line in zip(rows, lines, strict=True):
        if len(row) != width:
            shown = {",": "','", ";": "';'", "\t": "tab"}[delimiter]
            if len(row) < width:
                raise DataError(f"{len(row)} fields where the header has {width} ({shown}-delimited): "
                                "missing value", file=path, line=line, column=header[len(row)])
            raise DataError(f"{len(row)} fields where the header has {width} ({shown}-delimited): extra "
                            "value after the last column", file=path, line=line, column=header[-1])
    if ignored:
        notes = []
        for name in ignored:
            hit = difflib.get_close_matches(name, allowed, n=1)
            notes.append(f"{name!r}" + (f" (did you mean {hit[0]!r}?)" if hit else ""))
        plural = "s" if len(ignored) > 1 else ""
        warnings.warn(f"{path}: ignoring column{plural} {', '.join(notes)}, unknown to a {what} "
                      f"(known: {', '.join(allowed)})", DataWarning, stacklevel=3)
    # Blanks only: str.strip() also removes the ASCII separators U+001C-U+001F, which a text cell
    # must be refused for (Table.strings), not silently cleaned of.
    cells = {name: [row[j].strip(" \t") for row in rows] for j, name in enumerate(names) if name is not None}
    return Table(path, tuple(n for n in names if n is not None), header_line, cells,
                  np.asarray(lines, dtype=np.int64), file_names, factors)


def _alternative(option) -> tuple:
    return (option,) if isinstance(option, str) else tuple(option)


def _requirement_text(required, either, allowed) -> str:
    """What a file needs, as the missing-column message lists it, with the aliases and the "one of"s:
    ``time_s, omega_rad_s (or omega_rpm), tob_nm or motor_current_a``."""
    aliases = {}
    for alias, (known, _) in ALIASES.items():
        if known in allowed:
            aliases.setdefault(known, []).append(alias)

    def shown(name):
        return f"{name} (or {' or '.join(aliases[name])})" if name in aliases else name

    def option(o):
        names = _alternative(o)
        return shown(names[0]) if len(names) == 1 else "both " + " and ".join(shown(n) for n in names)

    return ", ".join([shown(n) for n in required] + [" or ".join(option(o) for o in group) for group in either])


# A header's unit in brackets against the suggested column's suffix: what renaming alone would get wrong.
_UNIT_IN_HEADER = re.compile(r"[\(\[]\s*([^\)\]]+?)\s*[\)\]]")
_CONVERSIONS = {("mm", "m"): "divide by 1000", ("um", "m"): "divide by 1e6", ("µm", "m"): "divide by 1e6",
                ("ms", "s"): "divide by 1000", ("kn", "n"): "multiply by 1000", ("kn m", "n m"): "multiply by 1000",
                ("knm", "n m"): "multiply by 1000", ("mm/s", "m/s"): "divide by 1000", ("ma", "a"): "divide by 1000",
                ("lbf", "n"): "multiply by 4.448", ("in", "m"): "multiply by 0.0254"}
_SUFFIX_UNIT = {"_s": "s", "_n": "n", "_m": "m", "_nm": "n m", "_a": "a", "_rad_s": "rad/s", "_m_s": "m/s",
                "_mm": "mm", "_mm_s": "mm/s", "_rpm": "rpm"}


def _unit_conversion(file_name: str, target: str) -> str:
    """" (in mm: divide by 1000)" where ``file_name`` names a unit, in brackets or as its own suffix
    (``bit_position_mm``), that ``target``'s suffix does not have and the conversion is known; "" otherwise."""
    found = _UNIT_IN_HEADER.search(file_name)
    if found is not None:
        shown = found.group(1)
    else:  # a unit as the name's own suffix, as after a first rename: bit_position_mm
        own = max((sfx for sfx in _SUFFIX_UNIT if file_name.lower().endswith(sfx)), key=len, default=None)
        if own is None:
            return ""
        shown = _SUFFIX_UNIT[own]
    unit = " ".join(shown.lower().replace("·", " ").replace("*", " ").split())
    suffix = max((sfx for sfx in _SUFFIX_UNIT if target.endswith(sfx)), key=len, default=None)
    if suffix is None:
        return ""
    wanted = _SUFFIX_UNIT[suffix]
    conversion = _CONVERSIONS.get((unit, wanted))
    return f" (in {shown}: {conversion} to get {target})" if conversion else ""


def _missing_columns(path, what, header_line, header, names, required, either, allowed, present, units_note):
    """Refuse, in one error, every required column and every ``either`` requirement the header lacks, each
    with the file's column it most likely is."""
    missing = [n for n in required if n not in present]
    unmet = [g for g in either if not any(all(c in present for c in _alternative(o)) for o in g)]
    if not missing and not unmet:
        return
    # What each requirement could be matched with: the column, or its alternatives, and their aliases.
    wanted = [[name] for name in missing]
    wanted += [[c for o in g for c in _alternative(o) if c not in present] for g in unmet]
    for targets in wanted:
        targets += [alias for alias, (known, _) in ALIASES.items() if known in targets and known in allowed]
    needed = {c for targets in wanted for c in targets}
    candidates = [(file_name, normalise_column_name(file_name)) for file_name, known in zip(header, names)
                  if known is None or known not in needed and known not in required]
    scored = sorted(((_match_score(norm, target), -i, k, file_name, target)
                     for k, targets in enumerate(wanted) for target in targets
                     for i, (file_name, norm) in enumerate(candidates)), reverse=True)
    hints, used_files, met = {}, set(), set()
    for score, _, k, file_name, target in scored:
        if score < 0.6:
            break
        if k in met or file_name in used_files:
            continue
        hints[k] = f"{file_name!r} → {target}?" + _unit_conversion(file_name, target)
        met.add(k)
        used_files.add(file_name)
    labels, firsts = list(missing), list(missing)
    for group in unmet:
        # the alternative closest to complete (rop_mm_s given, omega_rad_s not) is the one meant
        best = max(group, key=lambda o: sum(c in present for c in _alternative(o)))
        absent = [c for c in _alternative(best) if c not in present]
        firsts.append(absent[0])
        given = [c for c in _alternative(best) if c in present]
        labels.append(f"{', '.join(absent)} (beside {', '.join(given)})" if given else
                      " or ".join(" and ".join(_alternative(o)) for o in group))
    first = firsts[0]
    noun = "column" if len(labels) == 1 else "columns"
    message = f"missing {noun} {', '.join(labels)} (a {what} needs {_requirement_text(required, either, allowed)})"
    if hints:
        message += ("; the file has " + ", ".join(hints[k] for k in sorted(hints)) + ": rename "
                    + ("it" if len(hints) == 1 else "them") + " (a column's unit is its name's suffix: time_s is in s)")
    if units_note is not None:
        message += f"; and line {units_note[0]} {units_note[1]}"
    raise DataError(message, file=path, line=header_line, column=first)


# ---------------------------------------------------------------- cell checks


def _ids(table: Table, column: str = "test_id") -> list:
    ids = table.strings(column)
    first = {}
    for i, value in enumerate(ids):
        if value == "":
            raise table.error("an empty test id", i, column)
        if value in first:
            raise table.error(f"duplicate test id {value!r} (first on line {table.lines[first[value]]})",
                              i, column)
        first[value] = i
    return ids


def _choices(table: Table, column: str, allowed) -> list:
    values = table.strings(column)
    for i, value in enumerate(values):
        if value not in allowed:
            hit = difflib.get_close_matches(value, allowed, n=1)
            hint = f"; did you mean {hit[0]!r}?" if hit else ""
            raise table.error(f"unknown value {value!r}{hint} (allowed: {', '.join(allowed)})", i, column)
    return values


def _nonnegative(table: Table, column: str, values: np.ndarray, *, strict: bool = False,
                 noise: float = 0.0) -> None:
    """Refuse values < -noise (or <= 0 when strict), naming the first offending row."""
    bad = values <= 0 if strict else values < -noise
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        if strict:
            message = f"value {values[i]:.6g} must be > 0"
        elif noise > 0:
            message = f"value {values[i]:.6g} is negative beyond sensor noise (-{noise:.3g}); must be >= 0"
        else:
            message = f"value {values[i]:.6g} is negative; must be >= 0"
        raise table.error(message, i, column)
