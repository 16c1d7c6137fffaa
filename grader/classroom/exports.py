"""A result object (docs/results.md) in the formats graders upload elsewhere: Gradescope's and PrairieLearn's
autograder `results.json`, JUnit XML, and the class CSV. Pure functions; `docs/batch.md` documents the
mappings.

Points: every export shares one scale. A scene is worth ``100 * weight / total weight`` points (the scenes add
up to 100, the assignment score), and earns ``score * weight / total weight``. With the assignment's
``max_points`` (or a ``max_points`` argument) the points are scaled to that total: a scene is then worth
``max_points * weight / total weight`` and the Gradescope ``score`` is ``score / 100 * max_points``.

Hidden scenes follow the assignment's choice (`hidden_view`, `hidden_release`; grader.grading.visibility):

Gradescope (https://gradescope-autograders.readthedocs.io/en/latest/specs/): top level ``score`` (the whole
grade), ``execution_time`` (seconds, of the visible scenes), ``output`` (a summary of the visible scenes,
compile errors included) and ``tests``, one per scene: ``name``, ``score``, ``max_score``, ``output`` (the
diagnosis sentence and the notes) and ``visibility``. Visible scenes are ``visible``. Hidden scenes are named
``hidden scene N`` with an empty output; they carry their points and are ``after_published`` under
``nothing`` and ``pass_fail`` (shown once the instructor publishes the grades; Gradescope hides the total
until then), and under ``scores`` ``visible``, or ``after_due_date`` when the assignment has a release time
(set the Gradescope due date to it). ``pass_fail`` adds one test "hidden scenes (all together)" worth 0 points
whose output says passed or not passed, ``visible`` or ``after_due_date`` alike. (Gradescope's own ``hidden`` is
meant for tests that carry no points, so it is not used.)

PrairieLearn (external grader, https://prairielearn.readthedocs.io/en/latest/externalGrading/): ``gradable``,
``score`` in [0, 1], ``message``, ``tests`` [{``name``, ``points``, ``max_points``, ``message``, ``images``?}],
and ``format_errors`` when not gradable. PrairieLearn shows everything to the student at once, so its file is
made from the student view at the time of the run: the tests are the scenes the student sees (under
``scores`` the hidden ones as ``hidden-N (hidden scene)`` with points only; under ``pass_fail`` one 0-point
test with the bit) and ``score`` is the student view's score. A program that does not compile or breaks a
source limit is not gradable (PrairieLearn then neither awards nor costs an attempt); a timeout or a crash is
gradable and scores 0. Images are inline ``data:image/png;base64`` URLs of visible scenes; they are added most
useful first (difference, then student, then reference image, failing scenes before passing ones), each
downscaled by halves until it fits, and left out when even a small one would not: the file stays within
:data:`PRAIRIELEARN_MAX_BYTES`.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from PIL import Image

from grader.grading.result import Status
from grader.grading.visibility import hidden_passed, student_result

#: The name of the extra test that carries the pass/fail bit of the hidden scenes.
HIDDEN_TEST_NAME = "hidden scenes (all together)"
#: PrairieLearn limits results.json to "1 MB"; 10^6 bytes is within either reading of that.
PRAIRIELEARN_MAX_BYTES = 1_000_000
#: Gradescope documents no size limit; its page slows down with megabytes of output, so the same budget.
GRADESCOPE_MAX_BYTES = 1_000_000
#: Images are not downscaled below this width (pixels); below it they are left out.
MIN_IMAGE_WIDTH_PX = 24
#: Statuses whose submission could not be graded at all (Status: grader.grading.result).
NOT_GRADABLE: tuple[Status, ...] = ("compile_error", "invalid")

_IMAGE_LABELS = {"diff": "difference from the reference (brighter = larger error)", "student": "your image",
                 "reference": "reference image"}


@dataclass(frozen=True)
class SceneSpec:
    """An assignment scene as the exports need it (results of ungraded submissions have no scenes)."""

    name: str
    weight: float
    visibility: str


def scene_specs(assignment) -> list[SceneSpec]:
    """The assignment's scenes in order (`assignment` is a grader.spec.assignments.Assignment)."""
    return [SceneSpec(scene.name, entry.weight, entry.visibility) for entry, scene in assignment.loaded_scenes]


def _points(specs: Sequence[SceneSpec], result: dict,
            max_points: float | None = None) -> list[tuple[SceneSpec, dict | None, float, float]]:
    """(spec, scene result or None, points, max points) per scene; the scenes add up to `max_points` (None: 100)."""
    scale = 1.0 if max_points is None else max_points / 100.0
    total = (sum(s.weight for s in specs) or 1.0) / scale
    by_name = {s["name"]: s for s in result.get("scenes", [])}
    out = []
    for spec in specs:
        scene = by_name.get(spec.name) if result["status"] == "graded" else None
        max_points = 100.0 * spec.weight / total
        points = float(scene["score"]) * spec.weight / total if scene else 0.0
        out.append((spec, scene, round(points, 4), round(max_points, 4)))
    return out


def student_specs(specs: Sequence[SceneSpec], view: str) -> list[SceneSpec]:
    """The scenes of a student view (grader.grading.visibility) under the hidden-scene `view` in effect: the visible
    ones, then under `scores` the hidden ones as `hidden-1`, `hidden-2`, ... in order."""
    out = [s for s in specs if s.visibility == "visible"]
    if view == "scores":
        out += [SceneSpec(f"hidden-{i}", s.weight, "hidden")
                for i, s in enumerate((s for s in specs if s.visibility == "hidden"), 1)]
    return out


def hidden_sentence(hidden: dict | None) -> str | None:
    """The pass/fail bit of a student view's `hidden` block as a sentence (None: no bit to tell)."""
    if not hidden or hidden.get("view") != "pass_fail" or hidden.get("passed") is None:
        return None
    n = hidden["scenes"]
    return (f"The {n} hidden scene{'s' if n != 1 else ''} together: {'passed' if hidden['passed'] else 'not passed'} "
            f"(each must score at least {hidden['pass_score']:g}).")


def scene_feedback(scene: dict | None, status: str = "graded") -> str:
    """What a student should read about one scene: the diagnosis sentence, or what differs, and the notes."""
    if scene is not None and scene.get("metrics") is None:  # not rendered to the end, or a student's hidden scene
        return "\n".join(scene.get("notes") or []) or "A hidden scene: only its score is shown."
    if scene is None:
        return {"compile_error": "Not rendered: the program did not compile or does not match the course's "
                                 "interface (see the message above).",
                "timeout": "Not rendered: the program did not finish within the time limit.",
                "crashed": "Not rendered: the program crashed the renderer.",
                }.get(status, "Not rendered: the submission is not valid (see the message above).")
    lines = []
    d = scene.get("diagnosis")
    if d:
        lines.append(f"{d['title']}: {d['hint']}")
    elif scene["score"] < 100:
        fraction = scene["metrics"]["fraction_over_threshold"]
        lines.append(f"{100 * fraction:.1f} % of the pixels differ from the reference by more than the "
                     f"tolerance; no known mistake explains the difference.")
    else:
        lines.append("Matches the reference.")
    lines.extend(scene.get("notes", []))
    return "\n".join(lines)


def format_errors(result: dict) -> list[str]:
    """One string per compile / source error: where, what, and the offending line."""
    out = []
    for e in result.get("compile", {}).get("errors", []):
        stage = e.get("stage")
        where = ", ".join(x for x in (
            f"{stage} shader" if stage in ("vertex", "fragment") else None if stage == "source" else stage,
            e.get("file"),
            f"line {e['line']}" if e.get("line") else None,
            f"column {e['column']}" if e.get("column") else None) if x)
        text = f"{where}: {e['message']}" if where else e["message"]
        if e.get("source_line"):
            text += f"\n    {e['source_line'].strip()}"
        out.append(text)
    return out


def short_message(result: dict) -> str:
    """One line about a result that was not graded: the message's first line, and for compile and interface
    errors the first error itself (the first line alone can be just "vertex.glsl failed to compile:")."""
    first = (result.get("message") or "").splitlines()[0] if result.get("message") else ""
    errors = [e for e in result.get("compile", {}).get("errors", []) if e.get("severity", "error") == "error"]
    if not errors or not first.endswith(":"):
        return first
    detail = format_errors({"compile": {"errors": errors[:1]}})[0].splitlines()[0]
    text = f"{first[:-1]}: {detail}"
    return text + (f" (and {len(errors) - 1} more)" if len(errors) > 1 else "")


def result_summary(result: dict) -> str:
    """A paragraph about the whole submission."""
    if result["status"] == "graded":
        hidden = result.get("hidden")
        part = "the visible scenes of " if hidden and hidden.get("view") != "scores" else ""
        text = (f"Score {result['score']:.2f} / 100 on {part}assignment '{result['assignment']}' "
                f"(interface profile '{result['profile']}').")
        if result.get("matched_model"):
            from grader.grading.matching import describe_model
            words = describe_model(result.get("matched_shading"), result.get("matched_specular"))
            text += f" Your images match the reference lighting model {result['matched_model']} best" + \
                (f" ({words})." if words else ".")
        if (sentence := hidden_sentence(hidden)) is not None:
            text += " " + sentence
        return text
    errors = result.get("compile", {}).get("errors", [])
    if not any(e.get("source_line") for e in errors):  # the message says it all (interface problems too)
        return f"Not graded ({result['status']}): {result['message']}"
    return "\n".join([f"Not graded ({result['status']}): {result['message'].splitlines()[0]}", "",
                      *format_errors(result)])


# --- Gradescope ------------------------------------------------------------------------------------------

def _hidden_choice(assignment) -> tuple[str, bool, float]:
    """(view, has a release time, pass score) of an Assignment; the defaults without one."""
    if assignment is None:
        return "pass_fail", False, 100.0
    return assignment.hidden_view, assignment.hidden_release is not None, assignment.hidden_pass_score


def assignment_max_points(assignment) -> float | None:
    """The assignment's `max_points` (None: none given, or no assignment)."""
    return getattr(assignment, "max_points", None) if assignment is not None else None


def gradescope_results(result: dict, specs: Sequence[SceneSpec], assignment=None, *,
                       images: Mapping[str, Mapping[str, bytes]] | None = None,
                       max_points: float | None = None, max_bytes: int = GRADESCOPE_MAX_BYTES) -> dict:
    """Gradescope's autograder results.json for one grade record (the instructor's, every scene), hidden
    scenes as `assignment` (a grader.spec.assignments.Assignment; None: the defaults) chooses.

    Points are scaled to `max_points` (None: the assignment's, else 100). With `images` (scene -> kind -> PNG) the
    visible scenes' tests show them: their `output_format` is `html` with inline `data:` PNGs (Gradescope renders
    HTML output and keeps data URLs), fitted within `max_bytes` as for PrairieLearn."""
    view, has_release, pass_score = _hidden_choice(assignment)
    if max_points is None:
        max_points = assignment_max_points(assignment)
    shown_later = "after_due_date" if has_release else "visible"
    tests, n = [], 0
    for spec, scene, points, scene_max in _points(specs, result, max_points):
        test = {"name": spec.name, "score": points, "max_score": scene_max,
                "status": "passed" if scene is not None and scene["score"] >= 100 else "failed",
                "output": scene_feedback(scene, result["status"]), "visibility": "visible"}
        if spec.visibility == "hidden":
            n += 1
            test.update(name=f"hidden scene {n}", output="",
                        visibility=shown_later if view == "scores" else "after_published")
        tests.append(test)
    if view == "pass_fail" and n:
        passed = hidden_passed(result, pass_score)
        tests.append({"name": HIDDEN_TEST_NAME, "score": 0.0, "max_score": 0.0,
                      "status": "passed" if passed else "failed",
                      "output": f"{'Passed' if passed else 'Not passed'}: each hidden scene must score at least "
                                f"{pass_score:g}.",
                      "visibility": shown_later})
    visible_only = student_result(result, None)  # the summary shown at once: the visible scenes alone
    score = float(result["score"]) if max_points is None else round(float(result["score"]) * max_points / 100.0, 4)
    data = {"score": score,
            "execution_time": round(float(visible_only.get("duration_s") or 0.0), 2),
            "output": result_summary(visible_only), "tests": tests}
    if images:
        _gradescope_images(data, specs, result, images, max_bytes)
    return data


def _gradescope_images(data: dict, specs: Sequence[SceneSpec], result: dict,
                       images: Mapping[str, Mapping[str, bytes]], max_bytes: int) -> None:
    """The visible scenes' images in their tests' output, as HTML (the text escaped, the images inline)."""
    tests = data["tests"]
    for test in tests:
        test["images"] = []
    _fit_images(data, specs, result, images, max_bytes)
    for test in tests:
        shown = test.pop("images")
        if not shown:
            continue
        text = html.escape(test["output"])
        figures = "".join(f'<figure style="display:inline-block;margin:4px"><img src="{i["url"]}" '
                          f'alt="{html.escape(i["label"])}"><figcaption>{html.escape(i["label"])}</figcaption>'
                          f"</figure>" for i in shown)
        test["output"] = f'<p style="white-space:pre-wrap">{text}</p><div>{figures}</div>'
        test["output_format"] = "html"


# --- PrairieLearn ----------------------------------------------------------------------------------------

def prairielearn_results(result: dict, specs: Sequence[SceneSpec],
                         images: Mapping[str, Mapping[str, bytes]] | None = None, *,
                         max_bytes: int = PRAIRIELEARN_MAX_BYTES, max_points: float | None = None) -> dict:
    """PrairieLearn's external-grader results.json for one result object, images fitted within `max_bytes`, the
    tests' points scaled to `max_points` (None: 100; `score` is a fraction either way).

    For a student, `result` is the student view (grader.grading.visibility.student_result), `specs` its scenes
    (student_specs) and `images` those of its visible scenes."""
    status = result["status"]
    gradable = status not in NOT_GRADABLE
    data: dict = {"gradable": gradable, "score": round(float(result["score"]) / 100.0, 6),
                  "message": result_summary(result)}
    hidden = result.get("hidden")
    if not gradable:
        # PrairieLearn shows the message and then the format errors: the details once, in the format errors
        data["format_errors"] = format_errors(result) or [result["message"]]
        data["message"] = f"Not graded ({status}): " + ((result["message"] or "").splitlines() or [""])[0]
    tests = []
    for spec, scene, points, scene_max in _points(specs, result, max_points):
        name = spec.name if spec.visibility == "visible" else f"{spec.name} (hidden scene)"
        tests.append({"name": name, "points": points, "max_points": scene_max,
                      "message": scene_feedback(scene, status), "images": []})
    if hidden and hidden.get("view") == "pass_fail":
        tests.append({"name": HIDDEN_TEST_NAME, "points": 0.0, "max_points": 0.0,
                      "message": hidden_sentence(hidden) or "Not graded.", "images": []})
    data["tests"] = tests
    reduced = _fit_images(data, specs, result, images or {}, max_bytes)
    if reduced:
        data["message"] += (" Some images were downscaled or left out to keep these results within "
                            "PrairieLearn's 1 MB limit.")
        while _size(data) > max_bytes and _drop_last_image(data):
            pass
    if _size(data) > max_bytes:  # text alone too long (thousands of compile errors): shorten it
        data["message"] = data["message"][:20_000]
        if "format_errors" in data:
            data["format_errors"] = [e[:2_000] for e in data["format_errors"][:50]]
    for test in tests:
        if not test["images"]:
            del test["images"]
    return data


def _size(data: dict) -> int:
    return len(json.dumps(data).encode())


def _candidates(specs, result, images) -> list[tuple[int, str, str]]:
    """(test index, kind, label) most useful first: differences of failing scenes, then their images, ..."""
    scores = {s["name"]: s["score"] for s in result.get("scenes", [])}
    visible = [(i, s) for i, s in enumerate(specs) if s.visibility == "visible" and s.name in images
               and s.name in scores]
    failing = [(i, s) for i, s in visible if scores[s.name] < 100]
    passing = [(i, s) for i, s in visible if scores[s.name] >= 100]
    out: list[tuple[int, str, str]] = []
    for group, kinds in ((failing, ("diff", "student", "reference")), (passing, ("student", "reference", "diff"))):
        for kind in kinds:
            out.extend((i, kind, _IMAGE_LABELS[kind]) for i, s in group if kind in images[s.name])
    return out


def _fit_images(data: dict, specs, result, images, max_bytes: int) -> bool:
    """Add images while they fit; True when any was downscaled or left out."""
    size = _size(data)
    reduced = False
    for index, kind, label in _candidates(specs, result, images):
        png = images[specs[index].name][kind]
        for scaled, factor in _scaled(png):
            entry = {"label": label if factor == 1 else f"{label}, at 1/{factor} size",
                     "url": "data:image/png;base64," + base64.b64encode(scaled).decode()}
            grown = len(json.dumps(entry).encode()) + 2  # and ", " in the array
            if size + grown <= max_bytes:
                data["tests"][index]["images"].append(entry)
                size += grown
                reduced |= factor != 1
                break
        else:
            reduced = True
    return reduced


def _scaled(png: bytes):
    """The PNG, then halved, quartered, ... down to MIN_IMAGE_WIDTH_PX: (bytes, factor)."""
    yield png, 1
    with Image.open(io.BytesIO(png)) as opened:
        image = opened.convert("RGB") if opened.mode == "P" else opened  # heatmaps: box-filter colours, not indices
        image.load()
        factor = 2
        while image.width // factor >= MIN_IMAGE_WIDTH_PX:
            small = image.resize((image.width // factor, max(1, image.height // factor)), Image.Resampling.BOX)
            buffer = io.BytesIO()
            small.save(buffer, format="PNG", optimize=True)
            yield buffer.getvalue(), factor
            factor *= 2


def _drop_last_image(data: dict) -> bool:
    for test in reversed(data["tests"]):
        if test.get("images"):
            test["images"].pop()
            return True
    return False


# --- JUnit XML and CSV -----------------------------------------------------------------------------------

def junit_xml(results: Iterable[tuple[str, dict]], specs: Sequence[SceneSpec], *, name: str) -> bytes:
    """The class as JUnit XML: one <testsuite> per student, one <testcase> per scene.

    A scene scoring 100 passes; below 100 it is a <failure> (message: score and diagnosis); a submission that
    was not graded makes each of its scenes an <error> whose type is the status.
    """
    root = ET.Element("testsuites", name=name)
    totals = {"tests": 0, "failures": 0, "errors": 0, "time": 0.0}
    for student, result in results:
        suite = ET.SubElement(root, "testsuite", name=student)
        props = ET.SubElement(suite, "properties")
        for key in ("status", "score", "assignment", "profile", "matched_model"):
            ET.SubElement(props, "property", name=key, value=str(result.get(key)))
        failures = errors = 0
        for spec, scene, points, max_points in _points(specs, result):
            case = ET.SubElement(suite, "testcase", classname=student, name=spec.name)
            if scene is None:
                errors += 1
                err = ET.SubElement(case, "error", type=result["status"], message=result["message"])
                err.text = result_summary(result)
            elif scene["score"] < 100:
                failures += 1
                d = scene.get("diagnosis")
                message = f"score {scene['score']:.2f} / 100" + (f": {d['title']}" if d else "")
                fail = ET.SubElement(case, "failure", type=d["mistake_id"] if d else "mismatch", message=message)
                fail.text = scene_feedback(scene)
        duration = float(result.get("duration_s", 0.0))
        suite.set("tests", str(len(specs)))
        suite.set("failures", str(failures))
        suite.set("errors", str(errors))
        suite.set("skipped", "0")
        suite.set("time", f"{duration:.3f}")
        totals["tests"] += len(specs)
        totals["failures"] += failures
        totals["errors"] += errors
        totals["time"] += duration
    for key in ("tests", "failures", "errors"):
        root.set(key, str(totals[key]))
    root.set("time", f"{totals['time']:.3f}")
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


def summary_csv(results: Iterable[tuple[str, dict]], specs: Sequence[SceneSpec]) -> str:
    """student, status, total, then one column per scene (its 0-100 score; empty when not graded)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["student", "status", "total", *(s.name for s in specs)])
    for student, result in results:
        by_name = {s["name"]: s["score"] for s in result.get("scenes", [])}
        writer.writerow([student, result["status"], f"{float(result['score']):.2f}",
                         *(f"{by_name[s.name]:.2f}" if s.name in by_name else "" for s in specs)])
    return buffer.getvalue()
