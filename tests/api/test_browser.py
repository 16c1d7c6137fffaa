"""The web page in a real browser: headless Chromium (Debian's `chromium` package, which scripts/setup installs)
driven by Playwright, against a real `grader serve`, as a student and the instructor would use it.

A student signs in with their token, uploads a correct shader pair, waits, and sees the score, the diagnosis
area and every image load (naturalWidth > 0); of the hidden scene only one pass/fail sentence (the default
choice). They paste a shader that
does not compile and see the offending line highlighted with the compiler's message. The instructor's view
lists both submissions with scores and opens one. Screenshots go to /tmp (SCREENSHOTS) for a human to look at.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, expect, sync_playwright

from ._server import INSTRUCTOR_TOKEN, STUDENTS, TERMS_CASES, new_student

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run"]
SCREENSHOTS = Path("/tmp/shader-grader-browser")
GRADING_TIMEOUT_MS = 60_000


@pytest.fixture(scope="module")
def browser() -> Browser:
    assert CHROMIUM.exists(), f"{CHROMIUM} is missing: run ./scripts/setup (it installs Debian's chromium)"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture()
def page(browser: Browser):
    context = browser.new_context(viewport={"width": 1280, "height": 900}, locale="en-GB")
    pg = context.new_page()
    problems: list[str] = []
    pg.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
    pg.on("console", lambda msg: problems.append(f"console {msg.type}: {msg.text}") if msg.type == "error" else None)
    pg.problems = problems
    yield pg
    context.close()


def shot(page: Page, name: str) -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path


def sign_in(page: Page, token: str, expect_text: str) -> None:
    page.get_by_label("Access token").fill(token)
    page.get_by_role("button", name="Sign in").click()
    expect(page.locator("#whoami")).to_contain_text(expect_text)


def images_loaded(page: Page, scope: str) -> int:
    """Waits until every <img> under `scope` has decoded pixels; how many there are."""
    page.wait_for_function(
        """(scope) => { const imgs = [...document.querySelectorAll(scope + ' img')];
                        return imgs.length > 0 && imgs.every(i => i.complete && i.naturalWidth > 0); }""",
        arg=scope, timeout=15_000)
    return page.locator(f"{scope} img").count()


def test_student_and_instructor_use_the_page(server, unique, page: Page):
    name = unique("browser")
    token = new_student(server, name)
    page.goto(server.url)
    expect(page).to_have_title("shader-grader")
    sign_in(page, token, f"Signed in as {name}")
    expect(page.get_by_role("heading", name="Your submissions")).to_be_visible()
    expect(page.locator("#filters")).to_be_hidden()

    # A correct submission, uploaded as files.
    page.get_by_label("Assignment", exact=True).select_option("ambient")
    page.get_by_label("Interface profile").select_option("pv227")
    correct = STUDENTS / "ambient" / "correct-pv227"
    page.set_input_files("#vertex-file", str(correct / "vertex.glsl"))
    page.set_input_files("#fragment-file", str(correct / "fragment.glsl"))
    expect(page.get_by_label("Vertex shader", exact=True)).to_have_value(re.compile(r"#version"))
    page.get_by_role("button", name="Submit for grading").click()
    # the badge, not the status line: "running ... being graded now" contains "graded" too
    expect(page.locator("#detail-status .badge")).to_have_text("graded", timeout=GRADING_TIMEOUT_MS)
    expect(page.locator("#detail-score")).to_have_text("100 / 100")

    visible = page.locator("article.scene:not(.hidden-scene)")
    expect(visible).to_have_count(1)
    expect(visible.locator(".scene-score .value")).to_have_text("100")
    for caption in ("Reference", "Yours", "Difference (error heatmap)"):
        expect(visible.locator("figcaption", has_text=caption).first).to_be_visible()
    assert images_loaded(page, "#detail") == 5  # reference, yours, difference; the compare view's two

    # the hidden scene: one pass/fail for all hidden scenes together (the default choice), no card, no image
    expect(page.locator("article.hidden-scene")).to_have_count(0)
    expect(page.locator("#hidden-summary")).to_have_text(
        "The 1 hidden scene together: passed (each must score at least 100).")
    assert "ambient-pawns" not in page.content()

    # The difference column switches to the FLIP map; the compare view slides and flips.
    visible.get_by_role("button", name="Show FLIP map").click()
    expect(visible.locator(".shot-diff img")).to_have_attribute("data-kind", "flip")
    images_loaded(page, "#detail .shot-diff")
    expect(visible.locator(".shot-diff figcaption")).to_contain_text("FLIP perceptual map, mean ")  # made on demand
    visible.get_by_text("Compare: slide or flip").click()
    slider = visible.get_by_label("Reference ⟷ yours")
    expect(slider).to_be_visible()
    slider.fill("30")
    assert "70%" in visible.locator(".stack img.over").evaluate("el => el.style.clipPath")
    flip = visible.get_by_role("button", name="Flip reference / yours")
    flip.click()
    expect(visible.locator("output")).to_have_text("reference only")
    flip.click()
    expect(visible.locator("output")).to_have_text("yours only")
    shot(page, "1-student-graded")

    # The token is remembered across a reload; a broken shader, pasted.
    page.reload()
    expect(page.locator("#whoami")).to_contain_text(f"Signed in as {name}")
    broken = STUDENTS / "phong-shading" / "compile-error"
    page.get_by_label("Assignment", exact=True).select_option("phong-shading")
    page.get_by_label("Vertex shader", exact=True).fill((broken / "vertex.glsl").read_text())
    page.get_by_label("Fragment shader", exact=True).fill((broken / "fragment.glsl").read_text())
    page.get_by_role("button", name="Submit for grading").click()
    expect(page.locator("#detail-status")).to_contain_text("compile error", timeout=GRADING_TIMEOUT_MS)
    listing = page.locator("figure.source", has_text="Fragment shader")
    marked = listing.locator(".line.marked.error")
    expect(marked).to_have_count(1)
    expect(marked.locator(".ln")).to_have_text("35")
    expect(marked.locator(".src")).to_have_text(re.compile(r"normalize\(L \+ eye_dir\)"))
    expect(listing.locator(".annotation.error").first).to_contain_text("line 35, column 28")
    expect(listing.locator(".annotation.error").first).to_contain_text("`eye_dir' undeclared")
    assert listing.locator(".annotation.error .caret").first.text_content() == " " * 27 + "^"
    assert page.locator("article.scene").count() == 0
    rows = page.locator("#submissions tbody tr")
    expect(rows).to_have_count(2)
    expect(rows.nth(0)).to_contain_text("compile error")
    expect(rows.nth(1)).to_contain_text("graded")
    shot(page, "2-student-compile-error")

    # The instructor: every submission, filtered by student, and any of them opened.
    page.get_by_role("button", name="Sign out").click()
    sign_in(page, INSTRUCTOR_TOKEN, "Signed in as the instructor")
    expect(page.get_by_role("heading", name="All submissions")).to_be_visible()
    page.locator("#filter-student").select_option(name)
    rows = page.locator("#submissions tbody tr")
    expect(rows).to_have_count(2)
    expect(rows.nth(0)).to_contain_text("phong-shading")
    expect(rows.nth(0).locator(".score")).to_have_text("0")
    expect(rows.nth(1)).to_contain_text("ambient")
    expect(rows.nth(1).locator(".score")).to_have_text("100")
    expect(rows.nth(1).locator(".student")).to_have_text(name)
    rows.nth(1).get_by_role("link", name=re.compile("Open")).click()
    expect(page.locator("#detail-status")).to_contain_text("graded")
    hidden = page.locator("article.hidden-scene")
    expect(hidden.locator("h4")).to_contain_text("ambient-pawns")  # the instructor sees the hidden scene whole
    expect(hidden.locator(".tag")).to_have_text("hidden")
    expect(page.locator("#hidden-summary")).to_contain_text("Students see of the 1 hidden scene: one pass/fail")
    assert images_loaded(page, "#detail") == 10
    page.locator("#filter-status").select_option("compile_error")
    expect(rows).to_have_count(1)
    shot(page, "3-instructor")

    assert page.problems == [], page.problems


def test_an_interface_mismatch_is_not_shown_as_a_compile_error(server, unique, page: Page):
    name = unique("browser-interface")
    token = new_student(server, name)
    page.goto(server.url)
    sign_in(page, token, f"Signed in as {name}")
    page.get_by_label("Assignment", exact=True).select_option("diffuse")
    page.get_by_label("Interface profile").select_option("pv227")
    written_for_uniforms = STUDENTS / "diffuse" / "correct-uniforms"
    page.get_by_label("Vertex shader", exact=True).fill((written_for_uniforms / "vertex.glsl").read_text())
    page.get_by_label("Fragment shader", exact=True).fill((written_for_uniforms / "fragment.glsl").read_text())
    page.get_by_role("button", name="Submit for grading").click()
    expect(page.locator("#detail-status")).to_contain_text("compile error", timeout=GRADING_TIMEOUT_MS)
    box = page.locator("section.compile")
    expect(box.locator("h3")).to_have_text("The program does not match the course's interface")
    expect(box.locator(".binds-with")).to_contain_text("--profile uniforms")
    expect(box.locator(".diagnostic.general").first).to_contain_text("Interface")
    assert box.locator(".line.marked").count() == 0 and "did not compile" not in box.inner_text()
    assert page.problems == [], page.problems


def test_a_student_reads_the_lighting_terms_and_probes_a_pixel(server, unique, page: Page):
    name = unique("browser-probe")
    token = new_student(server, name)
    page.goto(server.url)
    sign_in(page, token, f"Signed in as {name}")
    page.get_by_label("Assignment", exact=True).select_option("diffuse")
    page.get_by_label("Interface profile").select_option("uniforms")
    # abs(N.L): a mistake no library variant explains, so the page explains it by the lighting terms
    two_sided = TERMS_CASES / "diffuse-abs-n-dot-l"
    page.get_by_label("Vertex shader", exact=True).fill((two_sided / "vertex.glsl").read_text())
    page.get_by_label("Fragment shader", exact=True).fill((two_sided / "fragment.glsl").read_text())
    page.get_by_role("button", name="Submit for grading").click()
    expect(page.locator("#detail-status .badge")).to_have_text("graded", timeout=GRADING_TIMEOUT_MS)
    card = page.locator("article.scene", has=page.locator("h4", has_text="diffuse-spheres"))

    # the terms: the diffuse term is the reference's and the far side is lit too; the residual map is shown
    terms = card.locator("details.terms-view")
    expect(terms).to_have_attribute("open", "")
    expect(terms.locator("tr[data-term='diffuse-0'] .verdict")).to_have_text("as reference")
    expect(terms.locator("tr[data-term='diffuse-back-0'] .verdict")).to_have_text("extra")
    expect(terms.locator("tr[data-term='diffuse-back-0']")).to_contain_text("lights the side facing away from light 0")
    images_loaded(page, "article.scene[data-scene='diffuse-spheres'] .terms-view")

    # a click on the centre of the student's image (a sphere there) probes that pixel
    student_img = card.locator(".shots img[data-kind='student']")
    images_loaded(page, "article.scene[data-scene='diffuse-spheres'] .shots")
    box = student_img.bounding_box()
    assert box is not None
    student_img.click(position={"x": box["width"] / 2, "y": box["height"] / 2})  # scrolled into view first
    panel = card.locator(".probe")
    expect(panel.locator("h5")).to_have_text(re.compile(r"Pixel \(1[78]\d, [78]\d\)"))
    expect(panel.locator("#probe-reference")).to_contain_text("(")
    expect(panel.locator("#probe-oracle")).to_contain_text("(")
    expect(panel.locator("table.probe-lights tbody tr")).to_have_count(1)
    expect(panel.locator("table.probe-lights thead")).to_contain_text("N·L")
    panel.scroll_into_view_if_needed()
    shot(page, "4-student-terms-and-probe")
    assert page.problems == [], page.problems
