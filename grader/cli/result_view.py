"""How `grader grade` prints one result: each thing said once.

Compile errors appear once (file:line:column, message, the offending line), not also as the message's summary of
them; an interface mismatch's explanation once; the table names each scene's diagnosis by its title and the
hint of each diagnosis follows the table once, with the scenes it applies to; the scoring rule once; a column
of the lighting terms' summary (docs/terms.md) when a scene was decomposed.
"""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.table import Table

from grader.grading.feedback import scoring_rule
from grader.grading.pipeline import GradeResult
from grader.spec.assignments import Assignment


def print_result(result: GradeResult, console: Console, *, assignment: Assignment,
                 names: dict[str, str] | None = None) -> None:
    """Print `result` (`names`: the submission's file name per stage, for the error positions)."""
    names = names or {}
    console.print(f"[bold]{result.assignment}[/] ({result.profile}): {result.status}, "
                  f"score [bold]{result.score:.2f}[/] / 100", highlight=False)
    listed = [e for e in result.errors if e.get("stage") not in ("interface", None)]
    if result.message:
        # the message of a compile error summarises the errors listed below: its first line is enough
        console.print(result.message.splitlines()[0] if listed else result.message, highlight=False, markup=False)
    for e in listed:
        where = ":".join(str(x) for x in (e.get("file") or names.get(e["stage"], e["stage"]), e.get("line"),
                                          e.get("column")) if x is not None)
        console.print(f"  {where}: {e['message']}", highlight=False, markup=False)
        if e.get("source_line"):
            console.print(f"      {e['source_line'].strip()}", highlight=False, markup=False)
    for w in result.warnings:
        if w.get("stage") == "interface":
            console.print(f"  note: {w['message']}", highlight=False, markup=False)
    if result.scenes:
        _print_scenes(result, console, assignment)
    if result.matched_model:
        from grader.grading.matching import describe_model
        console.print(f"best matching reference model: {result.matched_model}: "
                      f"{describe_model(result.matched_shading, result.matched_specular)}", highlight=False)


def _print_scenes(result: GradeResult, console: Console, assignment: Assignment) -> None:
    with_terms = any((s.get("terms") or {}).get("summary") for s in result.scenes)
    columns = ("scene", "visibility", "weight", "score", "diagnosis") + \
        (("lighting terms (docs/terms.md)",) if with_terms else ())
    table = Table(*columns)
    hints: dict[str, tuple[str, list[str]]] = {}  # title -> (hint, scenes), in order of first appearance
    notes: dict[str, list[str]] = {}
    for s in result.scenes:
        d = s.get("diagnosis")
        metrics = s.get("metrics")
        if d:
            cell = d["title"]
            hints.setdefault(d["title"], (d["hint"], []))[1].append(s["name"])
        elif metrics is None:
            cell = "not rendered"
        elif s["score"] < 100:
            cell = f"{100 * metrics['fraction_over_threshold']:.1f} % of pixels differ; no known mistake"
        else:
            cell = "matches"
        row = [s["name"], s["visibility"], f"{s['weight']:g}", f"{s['score']:.2f}", cell]
        table.add_row(*row, *([(s.get("terms") or {}).get("summary", "")] if with_terms else []))
        for note in s.get("notes") or []:
            if not note.startswith("Scoring:"):  # the rule is said once below
                notes.setdefault(note, []).append(s["name"])
    console.print(table)
    every = len(result.scenes)
    for title, (hint, scenes) in hints.items():
        on = "" if len(scenes) == every else f" ({', '.join(scenes)})"
        console.print(f"[bold]{title}[/]{on}: ", end="", highlight=False)
        console.print(hint, highlight=False, markup=False)
    for note, scenes in notes.items():
        on = "" if len(scenes) == every else f" ({', '.join(scenes)})"
        console.print(f"note{on}: {note}", highlight=False, markup=False)
    if any(s["score"] < 100 and s.get("metrics") is not None for s in result.scenes):
        console.print(scoring_rule(assignment.tolerances) + ".", highlight=False, markup=False)


def write_out_guide(out: Path, assignment: Assignment, flip: bool) -> None:
    """What `grader grade --out` writes beside the images: the difference images' colour scale and a guide."""
    from grader.imaging.images import diff_max_error, error_legend_png

    threshold = assignment.tolerances.threshold
    (out / "diff-legend.png").write_bytes(error_legend_png(threshold))
    lines = [
        "SCENE/reference.png  the reference lighting model's image",
        "SCENE/student.png    the submission's image (NaN pixels magenta)",
        f"SCENE/diff.png       the difference per pixel after a 3x3 edge allowance: black = none, red, yellow, white "
        f">= {diff_max_error(threshold):g} (display units 0..1); pixels over the tolerance "
        f"({threshold * 255:.3g}/255) are the ones that cost points. Colour scale: diff-legend.png",
    ]
    if flip:
        lines.append("SCENE/flip.png       FLIP perceptual error map (dark = none)")
    lines += ["result.json          the result object (docs/results.md)",
              scoring_rule(assignment.tolerances) + "."]
    (out / "README.txt").write_text("\n".join(lines) + "\n")
