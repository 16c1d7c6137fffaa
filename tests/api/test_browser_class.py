"""The instructor runs a class through the page, in a real browser (Debian's chromium driven by Playwright, as
tests/api/test_browser.py): the first page says where tokens come from; the instructor imports a CSV roster
(one row invalid, reported by line and column), downloads the new tokens as CSV, adds one more student; a
student signs in with a token from that file and submits; the submit line follows the grade to its end; the
instructor's gradebook shows the score (best and latest), downloads as CSV, and opens the submission, which
speaks about the student ("Theirs"), not "you"; a student is deactivated (signed in, they are told they
cannot submit) and a token revoked. Screenshots go
to /tmp/shader-grader-browser (SCREENSHOTS) for a human to look at."""

from __future__ import annotations

import csv
import io

from playwright.sync_api import Page, expect

from . import test_browser
from ._server import INSTRUCTOR_TOKEN, STUDENTS
from .test_browser import GRADING_TIMEOUT_MS, images_loaded, shot, sign_in

browser, page = test_browser.browser, test_browser.page  # the same fixtures: Debian's chromium, one context a test


def test_an_instructor_imports_a_roster_a_student_submits_and_the_gradebook_shows_the_score(server, unique,
                                                                                           page: Page, tmp_path):
    tag = unique("class")
    first, second, third = f"{tag} Jana Nováková", f"{tag} Petr Novák", f"{tag} Eva Svobodová"
    roster = tmp_path / "roster.csv"
    roster.write_text(f"id,name,email\n{tag}-1,{first},jana@example.org\n{tag}-2,\"{second}\",\n"
                      f"{tag}-3,Someone,not-an-address\n", encoding="utf-8")
    page.on("dialog", lambda dialog: dialog.accept())

    page.goto(server.url)
    welcome = page.locator("#welcome")
    expect(welcome).to_contain_text("your instructor gives you a token")
    expect(welcome).to_contain_text("instructor_token")
    shot(page, "class-0-first-page")

    sign_in(page, INSTRUCTOR_TOKEN, "Signed in as the instructor")
    expect(welcome).to_be_hidden()
    expect(page.get_by_role("heading", name="Class")).to_be_visible()
    page.set_input_files("#roster-file", str(roster))
    page.get_by_role("button", name="Import").click()
    expect(page.locator("#roster-status")).to_have_text("2 added, 0 skipped (on the list already), 1 invalid.")
    expect(page.locator(".roster-invalid li")).to_have_text(
        ["Line 4, email: 'not-an-address' is not an e-mail address"])
    box = page.locator("#token-box")
    expect(box.locator("tbody tr")).to_have_count(2)
    with page.expect_download() as info:
        page.get_by_role("button", name="Download the tokens (CSV)").click()
    tokens = {row["name"]: row["token"] for row in csv.DictReader(io.StringIO(info.value.path().read_text()))}
    assert set(tokens) == {first, second}
    expect(box.locator("tbody tr").first.locator(".token-value")).to_have_text(tokens[first])
    shot(page, "class-1-roster-imported")

    page.get_by_label("Name", exact=True).fill(third)
    page.get_by_role("button", name="Add the student").click()
    expect(page.locator("#add-student-status")).to_have_text(f"{third} added.")
    expect(box.locator("h3")).to_have_text(f"Token of {third}")
    students = page.locator("#students tbody tr")
    expect(students.filter(has_text=tag)).to_have_count(3)

    # the student: a token from the downloaded file, a correct submission; the status line follows it to the end
    page.get_by_role("button", name="Sign out").click()
    expect(welcome).to_be_visible()
    sign_in(page, tokens[first], f"Signed in as {first}")
    page.get_by_label("Assignment", exact=True).select_option("ambient")
    correct = STUDENTS / "ambient" / "correct-pv227"
    page.set_input_files("#vertex-file", str(correct / "vertex.glsl"))
    page.set_input_files("#fragment-file", str(correct / "fragment.glsl"))
    page.get_by_role("button", name="Submit for grading").click()
    expect(page.locator("#submit-status")).to_have_text("Graded: 100 / 100 (the result is below).",
                                                        timeout=GRADING_TIMEOUT_MS)
    expect(page.locator("#detail-score")).to_have_text("100 / 100")
    expect(page.locator(".shot-student figcaption")).to_have_text("Yours")
    expect(page.locator("#class-section")).to_be_hidden()
    expect(page.locator("#gradebook-section")).to_be_hidden()

    # the instructor's gradebook: the score, best and latest, as CSV; the submission opened from it
    page.get_by_role("button", name="Sign out").click()
    sign_in(page, INSTRUCTOR_TOKEN, "Signed in as the instructor")
    row = page.locator(f'#gradebook tbody tr[data-student="{first}"]')
    expect(row.locator('td[data-assignment="ambient"]')).to_have_text("100")
    second_cell = page.locator(f'#gradebook tbody tr[data-student="{second}"] td[data-assignment="ambient"]')
    expect(second_cell).to_have_text("–")
    page.get_by_label("latest submission").check()
    expect(page.locator("#gradebook-status")).to_contain_text("latest submission")
    expect(row.locator('td[data-assignment="ambient"]')).to_have_text("100")
    with page.expect_download() as info:
        page.get_by_role("button", name="Download CSV").click()
    assert info.value.suggested_filename.startswith("gradebook-latest-")
    lines = {r["name"]: r for r in csv.DictReader(io.StringIO(info.value.path().read_text()))}
    assert float(lines[first]["ambient"]) == 100.0 and lines[second]["ambient"] == ""
    assert lines[first]["external_id"] == f"{tag}-1"
    page.get_by_label("best submission").check()
    shot(page, "class-2-gradebook")

    row.locator('td[data-assignment="ambient"] a').click()
    expect(page.locator("#detail-status")).to_contain_text("graded")
    detail = page.locator("#detail")
    expect(detail.locator(".shot-student figcaption").first).to_have_text("Theirs")
    expect(detail.locator(".legend").first).to_contain_text("black where their image matches")
    expect(detail).to_contain_text(first)
    images_loaded(page, "#detail")
    text = detail.inner_text()
    assert "Yours" not in text and "your " not in text.lower().replace("your token", ""), text
    shot(page, "class-3-instructor-opens-the-submission")

    # deactivate one, revoke another's token: the table says so
    second_row = students.filter(has_text=second)
    second_row.get_by_role("button", name="Deactivate").click()
    expect(second_row.locator(".state")).to_have_text("deactivated")
    expect(second_row.get_by_role("button", name="Reactivate")).to_be_visible()
    first_row = students.filter(has_text=first)
    first_row.get_by_role("button", name="Revoke token").click()
    expect(first_row.locator(".state")).to_have_text("active, token revoked")
    expect(page.locator(f'#gradebook tbody tr[data-student="{second}"] .tag')).to_have_text("deactivated")
    assert server.client(tokens[first]).get("/api/me").status_code == 401
    shot(page, "class-4-students")

    # the deactivated student may sign in and read, and is told why there is nothing to submit with
    page.get_by_role("button", name="Sign out").click()
    sign_in(page, tokens[second], f"Signed in as {second}")
    expect(page.locator("#whoami")).to_contain_text("Deactivated by the instructor: you can read your results")
    expect(page.locator("#submit-section")).to_be_hidden()
    expect(page.get_by_role("heading", name="Your submissions")).to_be_visible()
    assert page.problems == [], page.problems
