"""The one shader loader: GLSL files plus `#define`s -> sources -> cached programs.

`#include "file.glsl"` is resolved relative to the including file. Defines are inserted after `#version`;
`#line` directives keep compiler line numbers pointing at the original files (string 0 is the main file,
string k the k-th included file).
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import moderngl

from grader.core.errors import GraderError
from grader.core.resources import data_dir
from grader.spec.scene import Effect, LightingModel, Scene, Shading, SpecularModel, active_light_count

REFERENCE_DIR = data_dir("reference_shaders")
INTERNAL_DIR = data_dir("glsl")

_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')
_VERSION = re.compile(r"^\s*#\s*version\b")

Defines = tuple[tuple[str, str], ...]


def _freeze(defines: Mapping[str, object] | Defines | None) -> Defines:
    items = defines.items() if isinstance(defines, Mapping) else (defines or ())
    return tuple(sorted((str(k), str(v)) for k, v in items))


def preprocess(path: Path, defines: Mapping[str, object] | Defines | None = None) -> str:
    """Source of `path` with includes expanded and defines inserted after its `#version` line."""
    includes: list[Path] = []

    def expand(file: Path, string_no: int, seen: tuple[Path, ...]) -> list[str]:
        try:
            lines = file.read_text(encoding="utf-8").splitlines()
        except FileNotFoundError:
            raise GraderError(f"shader file not found: {file}") from None
        out = []
        for no, line in enumerate(lines, start=1):
            m = _INCLUDE.match(line)
            if not m:
                out.append(line)
                continue
            inc = (file.parent / m.group(1)).resolve()
            if inc in seen:
                raise GraderError(f"{file}:{no}: recursive #include of {inc.name}")
            includes.append(inc)
            k = len(includes)
            out += [f"#line 1 {k}", *expand(inc, k, (*seen, inc)), f"#line {no + 1} {string_no}"]
        return out

    lines = expand(path.resolve(), 0, (path.resolve(),))
    for i, line in enumerate(lines):
        if _VERSION.match(line):
            extra = [f"#define {k} {v}".rstrip() for k, v in _freeze(defines)]
            return "\n".join([*lines[: i + 1], *extra, f"#line {i + 2} 0", *lines[i + 1:]]) + "\n"
    raise GraderError(f"{path}: no #version directive")


@lru_cache(maxsize=1)
def reference_version() -> str:
    """Identifies the reference implementation: the grader's version and a digest of every reference shader
    file. Part of every cache key of reference and variant renders."""
    from grader import __version__

    h = hashlib.sha256(__version__.encode())
    for path in sorted(REFERENCE_DIR.rglob("*")):
        if path.is_file():
            h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return f"{__version__}+{h.hexdigest()[:16]}"


def reference_defines(scene: Scene, model: LightingModel) -> Defines:
    """The #defines that specialise the reference program to exactly the effects a scene calls for."""
    effects = scene.effects
    d: dict[str, object] = {f"SHADING_{model.shading.name}": "", "LIGHT_COUNT": active_light_count(scene)}
    for effect, name in [(Effect.AMBIENT, "HAS_AMBIENT"), (Effect.DIFFUSE, "HAS_DIFFUSE"),
                         (Effect.SPECULAR, "HAS_SPECULAR"), (Effect.POSITIONAL, "HAS_POSITIONAL"),
                         (Effect.SPOT, "HAS_SPOT"), (Effect.ATTENUATION, "HAS_ATTENUATION")]:
        if effect in effects:
            d[name] = ""
    if Effect.SPECULAR in effects:
        d["SPECULAR_" + model.specular.name] = ""
    if scene.textured:
        d["HAS_TEXTURES"] = ""  # lighting maps (not an effect: they change colours, not the lighting)
    d.update(_convention_defines(scene, model))
    return _freeze(d)


def _convention_defines(scene: Scene, model: LightingModel) -> dict[str, str]:
    """The conventions' defines (grader.spec.conventions) that can change this scene's program: each only
    with the code it switches (a gating convention without a specular term would compile a twin program)."""
    needs = {"SPECULAR_UNGATED": Effect.SPECULAR in scene.effects, "SPOT_SMOOTH": Effect.SPOT in scene.effects,
             "RENORMALIZE_FRAGMENT_ONLY": model.shading is Shading.PHONG, "TWO_SIDED": True}
    return {k: v for k, v in model.conventions.defines().items() if needs[k]}


def all_effects_defines(model: LightingModel, light_count: int = 8) -> Defines:
    """Defines of a program that simulates every effect (what specialisation is measured against)."""
    d = {f"SHADING_{model.shading.name}": "", "LIGHT_COUNT": light_count, "SPECULAR_" + model.specular.name: ""}
    d.update({n: "" for n in ("HAS_AMBIENT", "HAS_DIFFUSE", "HAS_SPECULAR", "HAS_POSITIONAL", "HAS_SPOT",
                              "HAS_ATTENUATION")})
    return _freeze(d)


@dataclass(frozen=True)
class ProgramKey:
    vertex: Path
    fragment: Path
    defines: Defines


class ProgramCache:
    """Programs built from (files, defines), compiled once per context and released together."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self._programs: dict[ProgramKey, moderngl.Program] = {}
        self.compiles = 0

    def get(self, vertex: Path, fragment: Path, defines: Mapping[str, object] | Defines | None = None
            ) -> moderngl.Program:
        key = ProgramKey(Path(vertex).resolve(), Path(fragment).resolve(), _freeze(defines))
        program = self._programs.get(key)
        if program is None:
            vs, fs = preprocess(key.vertex, key.defines), preprocess(key.fragment, key.defines)
            try:  # the grader's own shaders: compiled once, not first checked stage by stage like a student's
                program = self.ctx.program(vertex_shader=vs, fragment_shader=fs)
            except moderngl.Error:
                from grader.engine.compiler import compile_program

                program, _warnings = compile_program(  # raises ShaderError with the driver's diagnostics
                    self.ctx, vs, fs, vertex_name=str(key.vertex), fragment_name=str(key.fragment))
            self._programs[key] = program
            self.compiles += 1
        return program

    def reference(self, scene: Scene, model: LightingModel) -> moderngl.Program:
        return self.get(REFERENCE_DIR / "reference.vert", REFERENCE_DIR / "reference.frag",
                        reference_defines(scene, model))

    def release(self) -> None:
        for program in self._programs.values():
            program.release()
        self._programs.clear()


__all__ = ["ProgramCache", "preprocess", "reference_defines", "all_effects_defines", "reference_version",
           "REFERENCE_DIR", "INTERNAL_DIR", "Shading", "SpecularModel"]
