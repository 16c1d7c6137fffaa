"""What the term decomposition adds to a whole grade, now and at a git revision (docs/terms.md, "Cost").

    .venv/bin/python scripts/terms_grade_cost.py [REV]      (REV: e.g. 7e177c6, before issue 16b; none: now)

In-process `grade()` of a few corpus submissions (tests/students) on a warm renderer, CPU time, best of 3,
`GradeOptions()` against `GradeOptions(terms="off")`; with REV, the pipeline's decomposition is REV's
(grader/grading/terms.py as at REV, loaded by scripts/terms_cost.py's `load_old`). One process per revision.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from grader.grading import terms
from grader.grading.pipeline import GradeOptions, grade
from grader.grading.submissions import load_submission
from grader.interface.profiles import load_profile
from grader.spec.assignments import resolve_assignment

ROOT = Path(__file__).resolve().parent.parent
STUDENTS = ROOT / "tests" / "students"
CASES = [("specular-phong", "shininess-ignored"), ("specular-phong", "no-clamp-specular"),
         ("spot-light", "spot-inverted"), ("multiple-lights", "correct-pv227")]


def main(rev: str | None) -> None:
    if rev:
        sys.path.insert(0, str(ROOT / "scripts"))
        from terms_cost import load_old

        old = load_old(rev)
        terms.decompose, terms.scene_terms = old.decompose, old.scene_terms  # what the pipeline imports
    for name, case in CASES:
        folder = STUDENTS / name / case
        profile = load_profile("pv227" if "#version 430" in (folder / "vertex.glsl").read_text() else "uniforms")
        assignment, submission = resolve_assignment(name), load_submission(folder)
        ms: dict[str, float] = {}
        under = 0
        for tag, options in (("off", GradeOptions(terms="off")), ("on", GradeOptions())):
            grade(submission, assignment, profile, options=options)  # warm: references, variants, term images
            times = []
            for _ in range(3):
                t = time.process_time()
                result = grade(submission, assignment, profile, options=options)
                times.append(time.process_time() - t)
            ms[tag] = 1000 * min(times)
            under = sum(1 for s in result.scenes if s["score"] < 100)
        print(f"{rev or 'now'}: {name}/{case}: {ms['off']:.0f} -> {ms['on']:.0f} ms, {under} scenes under 100, "
              f"+{(ms['on'] - ms['off']) / max(under, 1):.0f} ms a scene")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
