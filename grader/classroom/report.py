"""The HTML reports of `grader batch`: a class page (sortable table, score histogram, insights), and per
student the instructor's page (every scene, marked as the instructor's) and the student's page (the student
view of grader.grading.visibility: hidden scenes only as the assignment chooses, never their names or images).

The pages are Jinja2 templates (grader/classroom/templates/, autoescaped: student ids, sources, messages and
diagnoses come out as text). Every page is one self-contained file -- inline CSS, inline SVG, a few lines of
inline script for sorting, images as data: URLs -- so it reads offline and survives being mailed or copied alone.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping, Sequence
from typing import Any
from urllib.parse import quote

from jinja2 import Environment, PackageLoader, StrictUndefined
from markupsafe import Markup

from grader.classroom.exports import SceneSpec, format_errors, hidden_sentence, scene_feedback, short_message
from grader.grading.result import ResultObject

_ENV = Environment(loader=PackageLoader("grader.classroom", "templates"), autoescape=True,
                   undefined=StrictUndefined, trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)


def _score_class(score: float) -> str:
    return "full" if score >= 100 else "mid" if score >= 50 else "low"


def student_page_href(student: str) -> str:
    """The instructor's page of a student, relative to the class report (which is the instructor's too)."""
    return f"instructor/{quote(student, safe='')}/instructor.html"


_ENV.filters.update(student_href=student_page_href, score_class=_score_class)


# --- histogram -------------------------------------------------------------------------------------------

def histogram_svg(scores: Sequence[float], *, bins: int = 10, width: int = 480, height: int = 180) -> str:
    """Inline SVG bar chart of 0-100 scores in `bins` equal bins (100 falls in the last one)."""
    counts = [0] * bins
    for s in scores:
        counts[min(bins - 1, max(0, int(float(s) * bins // 100)))] += 1
    top = max(counts, default=0) or 1
    left, bottom, right, top_pad = 34, 26, 8, 14
    plot_w, plot_h = width - left - right, height - bottom - top_pad
    bar_w = plot_w / bins
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" role="img" '
             f'aria-label="score histogram" font-size="11" font-family="sans-serif">',
             f'<line x1="{left}" y1="{top_pad + plot_h}" x2="{left + plot_w}" y2="{top_pad + plot_h}" stroke="#888"/>']
    for i, c in enumerate(counts):
        h = plot_h * c / top
        x = left + i * bar_w
        lo, hi = 100 * i // bins, 100 * (i + 1) // bins
        label = f"{lo}-{hi}" + ("]" if i == bins - 1 else ")")
        parts.append(f'<rect x="{x + 1:.1f}" y="{top_pad + plot_h - h:.1f}" width="{bar_w - 2:.1f}" '
                     f'height="{h:.1f}" fill="#4a7fb5"><title>{c} student(s) scored [{label}</title></rect>')
        if c:
            parts.append(f'<text x="{x + bar_w / 2:.1f}" y="{top_pad + plot_h - h - 3:.1f}" '
                         f'text-anchor="middle">{c}</text>')
    for i in range(bins + 1):
        x = left + i * bar_w
        parts.append(f'<text x="{x:.1f}" y="{height - 10}" text-anchor="middle" fill="#555">{100 * i // bins}</text>')
    parts.append(f'<text x="4" y="{top_pad + plot_h / 2:.0f}" fill="#555" '
                 f'transform="rotate(-90 10 {top_pad + plot_h / 2:.0f})" text-anchor="middle">students</text>')
    parts.append("</svg>")
    return "".join(parts)


# --- class report ----------------------------------------------------------------------------------------

def class_report_html(*, assignment: Any, profile: str, specs: Sequence[SceneSpec],
                      results: Sequence[tuple[str, dict]], insights: dict, generated: str, version: str) -> str:
    """The class page: summary, histogram, sortable table (one row per student) and insights."""
    rows = []
    scores: list[float] = []
    for student, data in results:
        r = ResultObject.model_validate(data)
        by_name = {s.name: s for s in r.scenes}
        mistakes = sorted({s.diagnosis.mistake_id for s in r.scenes if s.diagnosis})
        # where no known mistake explains a scene, the lighting term its decomposition blames first
        terms = sorted({s.terms.blamed[0] for s in r.scenes if not s.diagnosis and s.terms and s.terms.blamed})
        named = mistakes + ([f"terms: {', '.join(terms)}"] if terms else [])
        note = ", ".join(named) if r.status == "graded" else short_message(data)
        rows.append({"student": student, "status": r.status, "score": r.score or 0.0, "note": note,
                     "cells": [by_name.get(spec.name) for spec in specs]})
        scores.append(r.score or 0.0)
    return _ENV.get_template("class_report.html").render(
        title=f"{assignment.title} ({assignment.name}) - class report", profile=profile, specs=specs, rows=rows,
        statuses=", ".join(f"{n} {s}" for s, n in insights["statuses"].items()), insights=insights,
        generated=generated, version=version, sortable=True,
        histogram=Markup(histogram_svg(scores)))  # numbers only: nothing to escape


# --- student page ----------------------------------------------------------------------------------------

_VIEWS = {"nothing": "nothing of them", "pass_fail": "one pass/fail for all of them together",
          "scores": "each one's score (no name, image or diagnosis)"}


def _terms_rows(scene) -> dict | None:
    """A scene's lighting-term decomposition for the page: its rows (counterparts only when present) and the
    residual's sentence; None when there is none."""
    terms = scene.terms if scene is not None else None
    if terms is None:
        return None
    rows = [{"title": t.title or t.id, "share": "–" if t.share is None else f"{t.share:.2f}", "verdict": t.verdict,
             "sentence": t.sentence} for t in terms.terms if t.verdict != "absent"]
    return {"rows": rows, "summary": terms.summary, "residual": terms.residual}


def student_page_html(*, student: str, result: dict, specs: Sequence[SceneSpec],
                      images: Mapping[str, Mapping[str, bytes]], sources: Mapping[str, str],
                      instructor: bool = False, hidden: dict | None = None) -> str:
    """One student's page: status, compile errors, and per scene the images, the diagnosis and the notes.

    The student's page is given the student view (grader.grading.visibility.student_result), its scenes
    (exports.student_specs) and the visible scenes' images; the instructor's page (`instructor`) the grade
    record, every scene and image, and `hidden` (visibility.hidden_block), and says whose page it is."""
    r = ResultObject.model_validate(result)
    visible_only = bool(r.hidden and r.hidden.view != "scores")
    hidden_choice = hidden_summary = None
    block = hidden if instructor else result.get("hidden")
    if block and instructor:
        release = f" from {block['release_at']}" if block.get("release_at") else ""
        hidden_choice = (f"The student is shown {_VIEWS[block['chosen']]} of the {block['scenes']} hidden scene(s)"
                         f"{release}; at this run: {_VIEWS[block['view']]}.")
    elif block:
        hidden_summary = hidden_sentence(block)
        if hidden_summary is None and block["view"] == "nothing":
            later = (f" until {block['release_at']}" if block.get("release_at") and block["chosen"] != "nothing"
                     else "")
            hidden_summary = f"The {block['scenes']} hidden scene(s) are not shown{later}."
    errors = format_errors(result) if any(x.source_line for x in r.compile.errors) else []
    # the message's first line, when the errors below say the rest (its summary repeats them in another form)
    message = (r.message.splitlines() or [""])[0] if errors else r.message
    warnings = [f"{w.stage}:{w.line}: {w.message}" for w in r.compile.warnings]
    by_name = {s.name: s for s in r.scenes}
    scenes = []
    for spec in specs:
        s = by_name.get(spec.name)
        d = s.diagnosis if s else None
        feedback = "\n".join(s.notes) if s and d else scene_feedback(
            s.model_dump(mode="json") if s else None, r.status)
        metrics = None
        if s and s.metrics is not None:
            m = s.metrics
            flip = "" if m.get("flip_mean") is None else f"; FLIP mean {m['flip_mean']:.4f}"
            metrics = (f"{100 * m['fraction_over_threshold']:.2f} % of pixels over the threshold "
                       f"({m['threshold']:.4f}); tolerant mean error {m['tolerant_mean_error']:.4f}{flip}; "
                       f"NaN pixels {m['nan_pixels']}.")
        scene_images = images.get(spec.name, {})
        figures = [(label, base64.b64encode(scene_images[k]).decode()) for k, label in
                   (("reference", "reference"), ("student", "student"), ("diff", "difference"),
                    ("residual", "residual of the lighting terms (red: brighter, blue: darker)"))
                   if k in scene_images]
        scenes.append({"spec": spec, "result": s, "diagnosis": d, "feedback": (feedback or "").splitlines(),
                       "metrics": metrics, "figures": figures, "terms": _terms_rows(s)})
    return _ENV.get_template("student_page.html").render(
        title=f"{student} - {r.assignment}" + (" (instructor)" if instructor else ""), student=student, r=r,
        instructor=instructor, visible_only=visible_only, hidden_choice=hidden_choice,
        hidden_summary=hidden_summary, message=message, errors=errors, warnings=warnings, scenes=scenes,
        sources=sources, sortable=False)
