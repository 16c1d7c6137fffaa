"""Naive variants of the reference shaders, for showing where the stable forms matter.

`naive_shaders(dest, forms)` copies reference_shaders/ into `dest` and rewrites it by plain text
substitution, one rewrite per form:

- "normalize": safe_normalize(v) becomes normalize(v) (v * inversesqrt(dot(v, v)): 0 * Inf for the zero
  vector, dot() overflowing to Inf or underflowing to 0 for huge or tiny vectors);
- "length": safe_length(v) becomes length(v) (sqrt(dot(v, v)), same overflow);
- "pow": safe_pow(x, s) becomes pow(x, s) (pow(0, 0) is undefined in GLSL);
- "ungated": the specular term loses its `N.L > 0` guard (specular leaks onto surfaces facing away);
- "unclamped": the final clamp to [0, 1] is dropped.

Every rewrite must apply exactly once: if the reference shaders change shape, building a variant fails
loudly instead of quietly rendering the reference. `render_files` draws a scene with such copied files the
way `Renderer.render_reference` draws the reference (same defines, uniforms and framebuffer).
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterable
from pathlib import Path

from grader.engine.render import Frame, Renderer, bind_reference_object, bind_scene_uniforms
from grader.engine.shaders import REFERENCE_DIR, reference_defines
from grader.spec.scene import LightingModel, Scene

# form -> (kind, target, replacement): "body" replaces the body of the named function, "text" a literal.
FORMS: dict[str, tuple[str, str, str]] = {
    "normalize": ("body", "safe_normalize", "return normalize(v);"),
    "length": ("body", "safe_length", "return length(v);"),
    "pow": ("body", "safe_pow", "return pow(x, s);"),
    "ungated": ("text", "if (NdotL > 0.0) {", "if (true) {"),
    "unclamped": ("text", "return clamp(colour, 0.0, 1.0);", "return colour;"),
}


def _replace_body(source: str, function: str, body: str) -> tuple[str, int]:
    """`source` with the body of every definition of `function` replaced by `body`; also the count."""
    head = re.compile(r"\b(?:float|vec[234])\s+" + re.escape(function) + r"\s*\([^)]*\)\s*\{")
    out, pos, count = [], 0, 0
    for m in head.finditer(source):
        if m.start() < pos:
            continue
        depth, i = 1, m.end()
        while depth:
            if i >= len(source):
                raise ValueError(f"unbalanced braces in the body of {function}")
            depth += {"{": 1, "}": -1}.get(source[i], 0)
            i += 1
        out += [source[pos:m.end()], " ", body, " }"]
        pos, count = i, count + 1
    out.append(source[pos:])
    return "".join(out), count


def naive_shaders(dest: Path, forms: Iterable[str]) -> Path:
    """A copy of reference_shaders/ in `dest` with the naive `forms`; returns the copy's folder."""
    folder = Path(dest) / ("naive-" + "-".join(sorted(forms)))
    shutil.copytree(REFERENCE_DIR, folder)
    files = sorted(folder.glob("*.glsl")) + sorted(folder.glob("*.vert")) + sorted(folder.glob("*.frag"))
    texts = {f: f.read_text(encoding="utf-8") for f in files}
    for form in forms:
        kind, target, replacement = FORMS[form]
        applied = 0
        for f, text in texts.items():
            if kind == "body":
                texts[f], n = _replace_body(text, target, replacement)
            else:
                n = text.count(target)
                texts[f] = text.replace(target, replacement)
            applied += n
        if applied != 1:
            raise AssertionError(f"naive form {form!r}: {target!r} found {applied} times in the reference "
                                 "shaders, expected exactly once (did they change?)")
    for f, text in texts.items():
        f.write_text(text, encoding="utf-8")
    return folder


def render_files(renderer: Renderer, scene: Scene, model: LightingModel, folder: Path) -> Frame:
    """Render `scene` with `folder`/reference.vert + reference.frag exactly as the reference is rendered."""
    size = (scene.image.width, scene.image.height)
    program = renderer.programs.get(folder / "reference.vert", folder / "reference.frag",
                                    reference_defines(scene, model))
    bind_scene_uniforms(program, scene, size)
    with renderer.target(size) as read:
        renderer.draw_objects(scene, program, bind_reference_object)
        (colour,), coverage = read()
    return Frame(colour, coverage)
