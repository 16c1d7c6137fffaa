"""The HTML reports of `grader batch`: a class page (sortable table, score histogram, insights), and per
student the instructor's page (every scene, marked as the instructor's) and the student's page (the student
view of grader.grading.visibility: hidden scenes only as the assignment chooses, never their names or images).

Every page is one self-contained file -- inline CSS, inline SVG, a few lines of inline script for sorting,
images as data: URLs -- so it reads offline and survives being mailed or copied alone.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping, Sequence
from urllib.parse import quote

from grader.classroom.exports import SceneSpec, format_errors, hidden_sentence, scene_feedback

_CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 2em auto; max-width: 1200px; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: .5em 0; } td, th { padding: .25em .6em; border-bottom: 1px solid #eee;
  text-align: left; vertical-align: top; }
th { background: #f4f4f4; } table.sortable th { cursor: pointer; user-select: none; }
th[data-order=asc]::after { content: " \\25B2"; } th[data-order=desc]::after { content: " \\25BC"; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.graded { color: #176317; } .compile_error, .invalid, .timeout, .crashed { color: #a01515; font-weight: 600; }
.low { background: #fde8e8; } .mid { background: #fff6dc; } .full { background: #e8f6e8; }
pre { background: #f7f7f7; padding: .6em; overflow-x: auto; white-space: pre-wrap; }
figure { display: inline-block; margin: .3em .6em .3em 0; } figcaption { font-size: .85em; color: #555; }
img { image-rendering: pixelated; border: 1px solid #ccc; max-width: 380px; }
.hint { font-size: 1.05em; } .muted { color: #666; }
.instructor-banner { background: #7a1010; color: #fff; padding: .6em 1em; font-weight: 600; border-radius: 4px; }
"""

_SORT_JS = """
document.querySelectorAll("table.sortable th").forEach((th, i) => th.addEventListener("click", () => {
  const table = th.closest("table"), body = table.tBodies[0], asc = th.dataset.order !== "asc";
  table.querySelectorAll("th").forEach(h => delete h.dataset.order);
  th.dataset.order = asc ? "asc" : "desc";
  const key = row => { const c = row.cells[i], v = c.dataset.sort ?? c.textContent.trim(), n = Number(v);
                       return v !== "" && !isNaN(n) ? n : v.toLowerCase(); };
  [...body.rows].sort((a, b) => { const x = key(a), y = key(b);
                                  return (x < y ? -1 : x > y ? 1 : 0) * (asc ? 1 : -1); })
    .forEach(row => body.appendChild(row));
}));
"""

e = html.escape


def _page(title: str, body: str, *, script: bool = False) -> str:
    js = f"<script>{_SORT_JS}</script>" if script else ""
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{e(title)}</title><style>{_CSS}</style></head>\n<body>\n{body}\n{js}</body></html>\n")


def _score_class(score: float) -> str:
    return "full" if score >= 100 else "mid" if score >= 50 else "low"


def student_page_href(student: str) -> str:
    """The instructor's page of a student, relative to the class report (which is the instructor's too)."""
    return f"instructor/{quote(student, safe='')}/instructor.html"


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

def class_report_html(*, assignment, profile: str, specs: Sequence[SceneSpec],
                      results: Sequence[tuple[str, dict]], insights: dict, generated: str, version: str) -> str:
    """The class page: summary, histogram, sortable table (one row per student) and insights."""
    title = f"{assignment.title} ({assignment.name}) - class report"
    statuses = ", ".join(f"{n} {e(s)}" for s, n in insights["statuses"].items())
    sc = insights["score"]
    head = (f"<h1>{e(title)}</h1><p class=\"muted\">Interface profile <b>{e(profile)}</b> · {len(results)} "
            f"students · {statuses} · generated {e(generated)} by shader-grader {e(version)}</p>")
    if sc["mean"] is not None:
        head += (f"<p>Score: mean <b>{sc['mean']:.2f}</b>, median {sc['median']:.2f}, min {sc['min']:.2f}, "
                 f"max {sc['max']:.2f} (ungraded submissions count as 0).</p>")
    head += histogram_svg([r["score"] for _, r in results])

    cols = "".join(f"<th title=\"{e(s.visibility)}, weight {s.weight:g}\">{e(s.name)}"
                   f"{' (hidden)' if s.visibility == 'hidden' else ''}</th>" for s in specs)
    rows = []
    for student, r in results:
        by_name = {s["name"]: s for s in r.get("scenes", [])}
        cells = []
        for spec in specs:
            s = by_name.get(spec.name)
            if s is None:
                cells.append('<td class="num" data-sort="-1"></td>')
            else:
                cells.append(f'<td class="num {_score_class(s["score"])}">{s["score"]:.2f}</td>')
        mistakes = sorted({s["diagnosis"]["mistake_id"] for s in r.get("scenes", []) if s.get("diagnosis")})
        note = ", ".join(mistakes) if r["status"] == "graded" else (r["message"].splitlines() or [""])[0]
        rows.append(f'<tr><td><a href="{e(student_page_href(student))}">{e(student)}</a></td>'
                    f'<td class="{e(r["status"])}">{e(r["status"])}</td>'
                    f'<td class="num {_score_class(r["score"])}">{r["score"]:.2f}</td>{"".join(cells)}'
                    f'<td>{e(note)}</td></tr>')
    table = (f"<h2>Students</h2><p class=\"muted\">Click a column to sort.</p>"
             f"<table class=\"sortable\" id=\"students\"><thead><tr><th>student</th><th>status</th><th>score</th>"
             f"{cols}<th>diagnosis / message</th></tr></thead><tbody>{''.join(rows)}</tbody></table>")
    return _page(title, head + table + _insights_html(insights), script=True)


def _links(students: Sequence[str]) -> str:
    return ", ".join(f'<a href="{e(student_page_href(s))}">{e(s)}</a>' for s in students)


def _insights_html(insights: dict) -> str:
    out = ["<h2>Diagnosed mistakes</h2>"]
    if insights["mistakes"]:
        out.append("<table class=\"sortable\"><thead><tr><th>mistake</th><th>students</th><th>scenes</th>"
                   "<th>what students are told</th><th>who</th></tr></thead><tbody>")
        for m in insights["mistakes"]:
            out.append(f"<tr><td><b>{e(m['title'])}</b><br><span class=\"muted\">{e(m['mistake_id'])}</span></td>"
                       f"<td class=\"num\">{m['count']}</td><td class=\"num\">{m['scenes']}</td>"
                       f"<td>{e(m['hint'])}</td><td>{_links(m['students'])}</td></tr>")
        out.append("</tbody></table>")
    else:
        out.append("<p>No known mistake was diagnosed.</p>")
    if insights["lost_points_undiagnosed"]:
        out.append(f"<p>Lost points on a scene no known mistake explains: "
                   f"{_links(insights['lost_points_undiagnosed'])}.</p>")

    out.append("<h2>Identical sources</h2><p class=\"muted\">Same vertex and fragment shader once comments and "
               "whitespace are removed.</p>")
    if insights["identical_sources"]:
        out.append("<table><thead><tr><th>students</th><th>byte-identical</th><th>scores</th></tr></thead><tbody>")
        for c in insights["identical_sources"]:
            out.append(f"<tr><td>{_links(c['students'])}</td><td>{'yes' if c['byte_identical'] else 'no'}</td>"
                       f"<td>{', '.join(f'{s:.2f}' for s in c['scores'])}</td></tr>")
        out.append("</tbody></table>")
    else:
        out.append("<p>None.</p>")

    out.append("<h2>Identical renders</h2><p class=\"muted\">Pixel-identical images on every scene. Correct "
               "solutions all render the reference, so full-score clusters are expected; identical wrong images, "
               "or identical images from different sources, are worth a look.</p>")
    if insights["identical_renders"]:
        out.append("<table><thead><tr><th>students</th><th>scores</th><th>distinct sources</th><th></th></tr>"
                   "</thead><tbody>")
        for c in insights["identical_renders"]:
            tag = "matches the reference (expected)" if c["matches_reference"] else "<b>identical wrong images</b>"
            out.append(f"<tr><td>{_links(c['students'])}</td><td>{', '.join(f'{s:.2f}' for s in c['scores'])}"
                       f"</td><td class=\"num\">{c['distinct_sources']}</td><td>{tag}</td></tr>")
        out.append("</tbody></table>")
    else:
        out.append("<p>None.</p>")
    return "".join(out)


# --- student page ----------------------------------------------------------------------------------------

def _img(png: bytes, caption: str) -> str:
    data = base64.b64encode(png).decode()
    return (f'<figure><img alt="{e(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{e(caption)}</figcaption></figure>")


_VIEWS = {"nothing": "nothing of them", "pass_fail": "one pass/fail for all of them together",
          "scores": "each one's score (no name, image or diagnosis)"}


def student_page_html(*, student: str, result: dict, specs: Sequence[SceneSpec],
                      images: Mapping[str, Mapping[str, bytes]], sources: Mapping[str, str],
                      instructor: bool = False, hidden: dict | None = None) -> str:
    """One student's page: status, compile errors, and per scene the images, the diagnosis and the notes.

    The student's page is given the student view (grader.grading.visibility.student_result), its scenes
    (exports.student_specs) and the visible scenes' images; the instructor's page (`instructor`) the grade
    record, every scene and image, and `hidden` (visibility.hidden_block), and says whose page it is."""
    r = result
    out = []
    if instructor:
        out += ['<p class="instructor-banner" id="instructor-banner">Instructor\'s page: it shows the hidden '
                'scenes. Do not send it to the student; their page is students/' + e(student) + '/report.html.</p>',
                '<p><a href="../../report.html">&larr; class report</a></p>']
    out += [f"<h1>{e(student)}</h1>",
            f"<p>Assignment <b>{e(r['assignment'])}</b>, profile <b>{e(r['profile'])}</b>: "
            f"<span class=\"{e(r['status'])}\">{e(r['status'])}</span>, score <b>{r['score']:.2f}</b> / 100"
            + (" (the visible scenes)" if r.get("hidden") and r["hidden"]["view"] != "scores" else "")
            + (f"; best matching reference model <b>{e(r['matched_model'])}</b>" if r.get("matched_model") else "")
            + "</p>"]
    block = hidden if instructor else r.get("hidden")
    if block:
        if instructor:
            release = f" from {block['release_at']}" if block.get("release_at") else ""
            out.append(f"<p class=\"muted\" id=\"hidden-choice\">The student is shown "
                       f"{e(_VIEWS[block['chosen']])} of the {block['scenes']} hidden scene(s){e(release)}; "
                       f"at this run: {e(_VIEWS[block['view']])}.</p>")
        else:
            sentence = hidden_sentence(block)
            if sentence is None and block["view"] == "nothing":
                later = (f" until {block['release_at']}" if block.get("release_at") and block["chosen"] != "nothing"
                         else "")
                sentence = f"The {block['scenes']} hidden scene(s) are not shown{later}."
            if sentence:
                out.append(f"<p id=\"hidden-summary\">{e(sentence)}</p>")
    if r.get("message"):
        out.append(f"<pre>{e(r['message'])}</pre>")
    errors = format_errors(r)
    if errors and any(x.get("source_line") for x in r["compile"]["errors"]):
        out.append("<h2>Compile errors</h2><pre>" + e("\n".join(errors)) + "</pre>")
    if r["compile"].get("warnings"):
        out.append("<h2>Warnings</h2><pre>" + e("\n".join(
            f"{w.get('stage')}:{w.get('line')}: {w['message']}" for w in r["compile"]["warnings"])) + "</pre>")
    by_name = {s["name"]: s for s in r.get("scenes", [])}
    for spec in specs:
        s = by_name.get(spec.name)
        out.append(f"<h2>{e(spec.name)} <span class=\"muted\">({e(spec.visibility)}, weight {spec.weight:g})</span>"
                   + (f" &mdash; {s['score']:.2f} / 100" if s else "") + "</h2>")
        feedback = scene_feedback(s, r["status"])
        d = s.get("diagnosis") if s else None
        if d:
            out.append(f"<p class=\"hint\"><b>{e(d['title'])}</b> <span class=\"muted\">({e(d['mistake_id'])})"
                       f"</span>: {e(d['hint'])}</p>")
            if d.get("alternatives"):
                out.append(f"<p class=\"muted\">Explained about as well by: "
                           f"{e(', '.join(map(str, d['alternatives'])))}</p>")
            feedback = "\n".join(s.get("notes", []))
        if feedback:
            out.append("".join(f"<p>{e(line)}</p>" for line in feedback.splitlines()))
        if s and s.get("metrics") is not None:
            m = s["metrics"]
            flip = "" if m.get("flip_mean") is None else f"; FLIP mean {m['flip_mean']:.4f}"
            out.append(f"<p class=\"muted\">{100 * m['fraction_over_threshold']:.2f} % of pixels over the "
                       f"threshold ({m['threshold']:.4f}); tolerant mean error {m['tolerant_mean_error']:.4f}"
                       f"{flip}; NaN pixels {m['nan_pixels']}.</p>")
        scene_images = images.get(spec.name, {})
        figs = [_img(scene_images[k], label) for k, label in
                (("reference", "reference"), ("student", "student"), ("diff", "difference")) if k in scene_images]
        if figs:
            out.append("<div>" + "".join(figs) + "</div>")
    if sources:
        out.append("<h2>Sources</h2>")
        for name, text in sources.items():
            out.append(f"<details><summary>{e(name)}</summary><pre>{e(text)}</pre></details>")
    return _page(f"{student} - {r['assignment']}" + (" (instructor)" if instructor else ""), "".join(out))
