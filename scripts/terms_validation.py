"""Regenerate docs/terms.md's validation tables by running the decomposition (the "blamed" columns are measured).

    .venv/bin/python scripts/terms_validation.py

Every library mistake's variant on its diagnosis target scene (tests/test_mistakes.py's TARGETS, the lecture's
conventions), and the mistakes the library does not know (tests/terms_cases/, graded on the multiple-lights
assignment); which rows must blame their term first is tests/test_terms.py's ONE_TERM, which it tests.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from test_mistakes import TARGETS  # noqa: E402
from test_terms import CASES, NOT_IN_LIBRARY, ONE_TERM, THRESHOLD  # noqa: E402

from grader.engine.render import Renderer  # noqa: E402
from grader.grading.mistakes import get_mistake, render_mistake  # noqa: E402
from grader.grading.pipeline import GradeOptions, grade  # noqa: E402
from grader.grading.submissions import load_submission  # noqa: E402
from grader.grading.terms import decompose  # noqa: E402
from grader.interface.profiles import load_profile  # noqa: E402
from grader.spec.assignments import resolve_assignment  # noqa: E402
from grader.spec.scene import resolve_scene  # noqa: E402

#: What each mistake changes (a description, not a measurement).
CHANGES = {
    "no-fragment-renormalize": "normals (every lit term's shape)",
    "no-vertex-renormalize": "normals",
    "model-matrix-normals": "normals",
    "phong-instead-of-blinn-phong": "specular (place/size)",
    "blinn-phong-instead-of-phong": "specular (place/size)",
    "gouraud-instead-of-phong": "shading frequency",
    "flat-instead-of-gouraud": "shading frequency",
    "specular-not-gated": "specular (extra)",
    "no-clamp-diffuse": "diffuse (negative)",
    "no-clamp-specular": "specular (undefined pow: black where R.V < 0)",
    "light-in-eye-space": "one light (direction)",
    "light-direction-reversed": "diffuse (other side)",
    "reflect-wrong-sign": "specular (place)",
    "eye-vector-reversed": "specular (place)",
    "eye-at-origin": "specular (place)",
    "directional-as-point": "one light (direction)",
    "spot-angle-vs-cosine": "one light (cone)",
    "spot-inverted": "one light (cone)",
    "spot-on-ambient": "ambient (scale)",
    "no-attenuation": "one light (falloff)",
    "attenuation-linear-d": "one light (falloff)",
    "half-vector-not-normalized": "specular (shape, saturates)",
    "shininess-ignored": "specular (shape)",
    "specular-diffuse-colour": "specular (colour)",
    "global-ambient-missing": "ambient (scale)",
    "first-light-only": "lights 1, 2 missing",
}

CASE_TITLES = {
    "ambient-times-n-dot-l": "ambient scaled by N.L",
    "specular-light-diffuse-colour": "specular coloured by the light's diffuse colour",
    "spot-without-exponent": "spot cone without its exponent",
    "attenuation-twice": "attenuation applied twice",
}


def library_rows() -> list[str]:
    renderer = Renderer()
    rows = ["| mistake | target scene | what it changes | blamed (the biggest change first) | right? |",
            "|---|---|---|---|---|"]
    try:
        for mistake_id, target in TARGETS.items():
            if not isinstance(target, str):
                continue  # the conventions' mistakes: not in this table
            scene = resolve_scene(target)
            ref = renderer.render_reference(scene)
            stu = render_mistake(renderer, scene, scene.default_model, get_mistake(mistake_id))
            report = decompose(renderer, scene, scene.default_model, stu, ref, threshold=THRESHOLD)
            by_id = {f.term.id: f for f in report.terms}
            first = by_id.get(report.blamed[0]) if report.blamed else None
            if mistake_id in ONE_TERM:
                ok = first is not None and first.term.kind == ONE_TERM[mistake_id][1]
                right = "yes (tested)" if ok else "**no**"
            else:
                right = "several terms change: listed"
            rows.append(f"| `{mistake_id}` | {target} | {CHANGES.get(mistake_id, '')} | {report.summary()} | "
                        f"{right} |")
    finally:
        renderer.release()
    return rows


def case_rows() -> list[str]:
    assignment = resolve_assignment("multiple-lights")
    names = [s.name for _, s in assignment.loaded_scenes]
    rows = ["| mistake (not in the library) | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for case in sorted(NOT_IN_LIBRARY):
        result = grade(load_submission(CASES / case), assignment, load_profile("pv227"),
                       options=GradeOptions(images=False, match_model=False, diagnose=True, terms="all"))
        cells = {s["name"]: f"{s['terms']['summary']} (score {s['score']:.0f})" for s in result.scenes}
        rows.append(f"| {CASE_TITLES.get(case, case)} | " + " | ".join(cells.get(n, "") for n in names) + " |")
    return rows


if __name__ == "__main__":
    print("\n".join(library_rows()))
    print()
    print("\n".join(case_rows()))
