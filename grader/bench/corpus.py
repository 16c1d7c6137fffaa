"""The corpus: which submissions of which assignments the benchmark grades, read from a folder passed in.

The folder is laid out as tests/students of a source checkout: ``<assignment>/<case>/`` with a vertex and a
fragment shader, where a case is correct-pv227, correct-uniforms or a mistake id. Every Case carries the folder
it is read from; nothing here reads a module-level path.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from grader.core.errors import InputError

if TYPE_CHECKING:
    from grader.interface.profiles import Profile

#: assignment -> its case folders: the sweep's corpus, the quick run's, and the throughput floor's submissions
#: (written for every light kind, graded on the package's bench/ten-scenes.toml).
Spec = Mapping[str, Sequence[str]]
FULL_CORPUS: Spec = {
    "phong-shading": ("correct-pv227", "correct-uniforms", "no-fragment-renormalize", "gouraud-instead-of-phong",
                      "eye-at-origin"),
    "specular-phong": ("correct-pv227", "correct-uniforms", "blinn-phong-instead-of-phong", "no-clamp-specular",
                       "reflect-wrong-sign", "shininess-ignored", "specular-not-gated", "writes-nan"),
    "diffuse": ("correct-pv227", "correct-uniforms", "light-direction-reversed", "model-matrix-normals",
                "no-vertex-renormalize"),
    "spot-light": ("correct-pv227", "correct-uniforms", "spot-angle-vs-cosine", "spot-inverted", "spot-on-ambient"),
    "multiple-lights": ("correct-pv227", "correct-uniforms", "directional-as-point", "first-light-only",
                        "global-ambient-missing"),
}
QUICK_CORPUS: Spec = {
    "phong-shading": ("no-fragment-renormalize",),
    "specular-phong": ("correct-uniforms",),
}
THROUGHPUT_CORPUS: Spec = {"multiple-lights": ("correct-pv227", "correct-uniforms", "directional-as-point",
                                               "first-light-only", "global-ambient-missing")}


@dataclass(frozen=True)
class Case:
    root: Path  # the corpus folder
    assignment: str
    case: str  # folder in <root>/<assignment>/: correct-pv227, correct-uniforms or a mistake id

    @property
    def folder(self) -> Path:
        return self.root / self.assignment / self.case

    @property
    def label(self) -> str:
        return f"{self.assignment}/{self.case}"


def cases_of(root: Path, spec: Spec) -> tuple[Case, ...]:
    """The cases of `spec` in the corpus at `root`, in the spec's order."""
    return tuple(Case(root, a, c) for a, names in spec.items() for c in names)


def assignment_cases(root: Path, assignment: str) -> tuple[Case, ...]:
    """Every case folder of `assignment` in the corpus at `root`, by name."""
    check_corpus(root, {assignment: ()})
    return tuple(Case(root, assignment, p.name) for p in sorted((root / assignment).iterdir()) if p.is_dir())


def check_corpus(root: Path, *specs: Spec) -> None:
    """Raise InputError naming --corpus and the path unless `root` holds every folder of `specs`."""
    where = f"--corpus {root}" + ("" if root.is_absolute() else f" ({root.absolute()})")
    if not root.is_dir():
        raise InputError(f"{where}: no such folder (the benchmark's corpus is tests/students of a source "
                         "checkout: run from the checkout's root or pass --corpus DIR)")
    missing = [f"{a}/{c}" if c else a for spec in specs for a, names in spec.items() for c in (names or ("",))
               if not (root / a / c).is_dir()]
    if missing:
        raise InputError(f"{where}: not the benchmark's corpus, it has no folder "
                         f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''} (expected tests/students of a "
                         "source checkout)")


@dataclass
class Source:
    case: Case
    vertex: str
    fragment: str
    profile: Profile

    def unique(self, tag: str) -> tuple[str, str]:
        """The sources with a comment that makes them new to the driver (no shader-cache hits across runs)."""
        return self.vertex + f"\n// bench {tag}\n", self.fragment + f"\n// bench {tag}\n"


def load_sources(cases: Sequence[Case]) -> list[Source]:
    """Each case's two shaders and its interface profile (pv227 is GLSL 4.30 in the corpus, uniforms 3.30)."""
    from grader.grading.submissions import find_shaders
    from grader.interface.profiles import load_profile

    out = []
    for case in cases:
        vs, fs = (p.read_text(encoding="utf-8") for p in find_shaders(case.folder))
        profile = "pv227" if "#version 430" in vs else "uniforms"
        out.append(Source(case, vs, fs, load_profile(profile)))
    return out
