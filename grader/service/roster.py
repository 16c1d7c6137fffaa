"""A class roster as a CSV file, read row by row: what can be added, and every row that cannot, with its line
and field. Nothing here touches the database (crud.import_roster does).

The file: UTF-8 (a spreadsheet's byte-order mark is fine), a header line, then one student a line. Columns, by
header name (any case, any order): `name` (required), `id` (the course's own id; also `external_id`,
`student_id`), `email` (also `e-mail`, `mail`); other columns are ignored and reported. Commas separate fields;
a header with semicolons or tabs and no comma (a spreadsheet in some locales) switches to those. Blank lines
are skipped. A row is invalid when its name is missing or not one line of text of at most 100 characters, its
id or e-mail is malformed, it has more fields than the header, or it repeats the name or id of an earlier row.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from grader.core.errors import InputError

#: Rows one import may hold (a term's class is a few hundred).
MAX_ROWS = 5000
MAX_NAME, MAX_ID, MAX_EMAIL = 100, 100, 200
_ALIASES = {"name": "name", "full name": "name", "student": "name",
            "id": "external_id", "external_id": "external_id", "student_id": "external_id",
            "email": "email", "e-mail": "email", "mail": "email"}
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")
_EMAIL = re.compile(r"^[^@\s,;<>\"]+@[^@\s,;<>\"]+\.[^@\s,;<>\"]+$")
#: The columns of the tokens CSV a roster import gives (once).
TOKEN_COLUMNS = ("student_id", "external_id", "name", "email", "token")
#: A spreadsheet runs a cell that starts with one of these as a formula (CSV injection).
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


class RosterError(InputError):
    """The file as a whole cannot be read as a roster (not UTF-8, no header, no `name` column, too long)."""


@dataclass(frozen=True)
class RosterRow:
    line: int
    name: str
    external_id: str | None
    email: str | None


@dataclass(frozen=True)
class RowProblem:
    line: int
    field: str | None  # the column to blame (its header name), None: the row as a whole
    detail: str


@dataclass
class ParsedRoster:
    rows: list[RosterRow] = field(default_factory=list)
    invalid: list[RowProblem] = field(default_factory=list)
    ignored_columns: list[str] = field(default_factory=list)


def _text(data: bytes) -> str:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise RosterError(f"the roster is not UTF-8 text: invalid byte 0x{data[exc.start]:02x} at byte offset "
                          f"{exc.start} (save it as CSV UTF-8)", line=line, field="roster") from None
    return text.removeprefix("\ufeff")


def _delimiter(header: str) -> str:
    if "," not in header:
        for candidate in (";", "\t"):
            if candidate in header:
                return candidate
    return ","


def _check(value: str, column: str, limit: int) -> str | None:
    """The problem with one cell's text, or None."""
    if _CONTROL.search(value):
        return f"{column} contains a control character (a tab or line break inside the cell?)"
    if len(value) > limit:
        return f"{column} is {len(value)} characters long, over the limit of {limit}"
    return None


def parse_roster(data: bytes) -> ParsedRoster:
    """The roster's rows that can be added and every row that cannot (line, field, why); a RosterError when
    the file as a whole is not a roster."""
    text = _text(data)
    first = next((line for line in text.splitlines() if line.strip()), None)
    if first is None:
        raise RosterError("the roster is empty: expected a header line such as 'id,name,email', then one student "
                          "a line", line=1, field="roster")
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=_delimiter(first), strict=True)
    parsed = ParsedRoster()
    columns: list[str | None] | None = None
    header_names: list[str] = []
    header_line = 0
    seen_names: dict[str, int] = {}
    seen_ids: dict[str, int] = {}
    end_of_previous = 0
    try:
        for record in reader:
            line, end_of_previous = end_of_previous + 1, reader.line_num
            if not any(cell.strip() for cell in record):
                continue  # a blank line (or only separators)
            if columns is None:
                header_line = line
                header_names = [cell.strip() for cell in record]
                columns = _columns(header_names, line, parsed)
                continue
            if len(parsed.rows) + len(parsed.invalid) >= MAX_ROWS:
                raise RosterError(f"the roster has more than {MAX_ROWS} students: import it in parts", line=line,
                                  field="roster")
            _row(record, line, columns, header_names, parsed, seen_names, seen_ids)
    except csv.Error as exc:
        raise RosterError(f"the roster is not well-formed CSV from this line on: {exc} (a quote that is never "
                          "closed?)", line=end_of_previous + 1, field="roster") from None
    if columns is not None and not parsed.rows and not parsed.invalid:
        raise RosterError("the roster has a header but no students", line=header_line, field="roster")
    return parsed


def _columns(header: list[str], line: int, parsed: ParsedRoster) -> list[str | None]:
    columns: list[str | None] = []
    for cell in header:
        key = _ALIASES.get(cell.lower())
        if key is not None and key in columns:
            raise RosterError(f"the header names the {key.replace('external_id', 'id')} column twice", line=line,
                              field=cell)
        if key is None:
            parsed.ignored_columns.append(cell)
        columns.append(key)
    if "name" not in columns:
        raise RosterError(f"the header ({', '.join(header)}) has no 'name' column: expected a header line such as "
                          "'id,name,email'", line=line, field="name")
    return columns


def _row(record: Sequence[str], line: int, columns: list[str | None], header: list[str], parsed: ParsedRoster,
         seen_names: dict[str, int], seen_ids: dict[str, int]) -> None:
    def bad(column: str | None, detail: str) -> None:
        shown = None if column is None else header[columns.index(column)]
        parsed.invalid.append(RowProblem(line, shown, detail))

    if len(record) > len(columns):
        bad(None, f"{len(record)} fields, but the header has {len(columns)} (an unquoted comma in a cell?)")
        return
    cells = {key: record[i].strip() for i, key in enumerate(columns) if key is not None and i < len(record)}
    name, external_id, email = cells.get("name", ""), cells.get("external_id", ""), cells.get("email", "")
    if not name:
        bad("name", "the name is empty")
        return
    for column, value, limit in (("name", name, MAX_NAME), ("external_id", external_id, MAX_ID),
                                 ("email", email, MAX_EMAIL)):
        problem = _check(value, header[columns.index(column)] if column in columns else column, limit)
        if problem:
            bad(column, problem)
            return
    if email and not _EMAIL.match(email):
        bad("email", f"'{email}' is not an e-mail address")
        return
    if name in seen_names:
        bad("name", f"the same name as line {seen_names[name]}")
        return
    if external_id and external_id in seen_ids:
        bad("external_id", f"the same id as line {seen_ids[external_id]}")
        return
    seen_names[name] = line
    if external_id:
        seen_ids[external_id] = line
    parsed.rows.append(RosterRow(line, name, external_id or None, email or None))


def safe_cell(value: object) -> object:
    """A CSV cell a spreadsheet shows as text: a string starting with = + - @ (or a tab or carriage return) gets
    a leading apostrophe, so it is never run as a formula. Numbers and None pass unchanged."""
    if isinstance(value, str) and value.startswith(_FORMULA_START):
        return "'" + value
    return value


def to_csv(header: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """CSV text (CRLF line ends, as RFC 4180 and spreadsheets expect) with every cell made safe: text quoted,
    formula starts neutralised, None an empty cell, numbers as they are."""
    out = io.StringIO()
    writer = csv.writer(out, quoting=csv.QUOTE_MINIMAL, lineterminator="\r\n")
    writer.writerow([safe_cell(h) for h in header])
    for row in rows:
        writer.writerow(["" if v is None else safe_cell(v) for v in row])
    return out.getvalue()
