"""A CSV roster read row by row (grader.service.roster): every row added or reported with its line and column,
whole-file problems named by line; CSV written so a spreadsheet never runs a cell as a formula."""

from __future__ import annotations

import csv
import io

import pytest

from grader.service.roster import MAX_ROWS, RosterError, parse_roster, safe_cell, to_csv
from grader.service.security import new_token


def test_a_roster_is_read_with_lines_and_every_bad_row_is_reported_by_line_and_column():
    text = ("\ufeffID,Name,E-mail,group\r\n"
            "x1,Jana Nováková,jana@example.org,A\r\n"
            "\r\n"
            "x2,\"Novák, Petr\",petr@example.org,B\r\n"
            "x3,,nobody@example.org,B\r\n"
            "x4,Eva,not-an-address,B\r\n"
            "x1,Karel,karel@example.org,A\r\n"
            "x5,Jana Nováková,,A\r\n"
            "x6,Too,many,fields,here\r\n"
            "\"x7\",\"Multi\nline\",m@example.org,C\r\n"
            ",Lída,,\r\n")
    roster = parse_roster(text.encode())
    assert [(r.line, r.name, r.external_id, r.email) for r in roster.rows] == [
        (2, "Jana Nováková", "x1", "jana@example.org"), (4, "Novák, Petr", "x2", "petr@example.org"),
        (12, "Lída", None, None)]
    assert [(p.line, p.field) for p in roster.invalid] == [
        (5, "Name"), (6, "E-mail"), (7, "ID"), (8, "Name"), (9, None), (10, "Name")]
    details = {p.line: p.detail for p in roster.invalid}
    assert details[5] == "the name is empty"
    assert details[6] == "'not-an-address' is not an e-mail address"
    assert details[7] == "the same id as line 2" and details[8] == "the same name as line 2"
    assert details[9].startswith("5 fields, but the header has 4")
    assert "control character" in details[10]
    assert roster.ignored_columns == ["group"]


@pytest.mark.parametrize(("data", "line", "words"), [
    (b"", 1, "the roster is empty"),
    (b"id,email\nx1,a@b.cz\n", 1, "has no 'name' column"),
    (b"name,name\nA,B\n", 1, "names the name column twice"),
    (b"name\n", 1, "a header but no students"),
    (b"name\nAda\nB\xe9la\n", 3, "not UTF-8 text: invalid byte 0xe9 at byte offset 10"),
    (b'name\nAda\n"unclosed\n', 3, "not well-formed CSV"),
])
def test_a_file_that_is_not_a_roster_is_one_error_naming_the_line(data, line, words):
    with pytest.raises(RosterError) as info:
        parse_roster(data)
    assert info.value.line == line and words in info.value.detail, (info.value.line, info.value.detail)


def test_semicolons_from_a_spreadsheet_work_and_the_row_limit_holds():
    roster = parse_roster(b"name;id\nAda;7\n")
    assert [(r.name, r.external_id) for r in roster.rows] == [("Ada", "7")]
    too_many = "name\n" + "".join(f"s{i}\n" for i in range(MAX_ROWS + 1))
    with pytest.raises(RosterError, match=f"more than {MAX_ROWS}"):
        parse_roster(too_many.encode())


def test_csv_cells_never_start_a_formula_and_tokens_never_need_it():
    rows = [["=1+1", "+420 123", "-2", "@SUM(A1)", "\tx", "plain", 12.5, None]]
    text = to_csv(["a", "b", "c", "d", "e", "f", "g", "h"], rows)
    (cells,) = list(csv.reader(io.StringIO(text)))[1:]
    assert cells == ["'=1+1", "'+420 123", "'-2", "'@SUM(A1)", "'\tx", "plain", "12.5", ""]
    assert all(not c.startswith(("=", "+", "-", "@", "\t")) for c in cells)
    assert safe_cell(3) == 3
    assert all(not new_token().startswith("-") for _ in range(2000))  # shown in the tokens CSV as they are
