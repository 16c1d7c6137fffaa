"""Find a submission's vertex and fragment shader in a folder.

Accepted names: `*.vert` / `*.frag`, `vertex.glsl` / `fragment.glsl`, `*_vertex.glsl` / `*_fragment.glsl`
(also `*.vs`/`*.fs` is NOT accepted: ambiguous conventions are refused rather than guessed).
"""

from __future__ import annotations

from pathlib import Path

from grader.core.errors import InputError
from grader.grading.pipeline import Submission

_PATTERNS = {
    "vertex": ("*.vert", "vertex.glsl", "*_vertex.glsl"),
    "fragment": ("*.frag", "fragment.glsl", "*_fragment.glsl"),
}


def find_shaders(folder: str | Path) -> tuple[Path, Path]:
    """The (vertex, fragment) shader files of a submission folder; anything missing or ambiguous is an error."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("not a folder with a vertex and a fragment shader", file=str(folder))
    found: dict[str, Path] = {}
    for stage, patterns in _PATTERNS.items():
        matches = sorted({p for pattern in patterns for p in folder.glob(pattern) if p.is_file()})
        if not matches:
            raise InputError(f"no {stage} shader: expected one of {', '.join(patterns)}", file=str(folder))
        if len(matches) > 1:
            names = ", ".join(p.name for p in matches)
            raise InputError(f"ambiguous {stage} shader: {names} all match; keep exactly one", file=str(folder))
        found[stage] = matches[0]
    return found["vertex"], found["fragment"]


def load_submission(folder: str | Path) -> Submission:
    """Read a submission folder's two shaders as bytes (limits and UTF-8 are checked when grading)."""
    vertex, fragment = find_shaders(folder)
    return Submission(vertex.read_bytes(), fragment.read_bytes(), vertex_name=vertex.name,
                      fragment_name=fragment.name)
