"""Find a submission's vertex and fragment shader in a folder.

Accepted names: `*.vert` / `*.frag`, `*.vs` / `*.fs`, `vertex.glsl` / `fragment.glsl`, `*_vertex.glsl` /
`*_fragment.glsl` (the page's file pickers take `.vs`/`.fs` too). A name that says no stage (`shader.glsl`) is
not guessed.
"""

from __future__ import annotations

from pathlib import Path

from grader.core.errors import InputError
from grader.grading.pipeline import Submission

_PATTERNS = {
    "vertex": ("*.vert", "*.vs", "vertex.glsl", "*_vertex.glsl"),
    "fragment": ("*.frag", "*.fs", "fragment.glsl", "*_fragment.glsl"),
}


def find_shaders(folder: str | Path) -> tuple[Path, Path]:
    """The (vertex, fragment) shader files of a submission folder; anything missing or ambiguous is an error."""
    folder = Path(folder)
    if not folder.exists():
        raise InputError("no such file or folder", file=str(folder))
    if not folder.is_dir():
        raise InputError("is a file, not a folder: give the folder that holds the vertex and the fragment shader",
                         file=str(folder))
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
