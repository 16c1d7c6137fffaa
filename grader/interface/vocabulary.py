"""The vocabulary of an interface profile: the quantities (`VOCABULARY`) a profile can map a program's names to.

Each quantity has a GLSL type (or a few), a scope (per frame or per object), a space and a way to compute it
from a frame (camera, lights) and an object (model matrices, material). Light quantities are `light[i].NAME`;
profile files name them `light[{i}].NAME` or `light[N].NAME` (`parse_quantity`).
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grader.core.errors import GraderError
from grader.spec.scene import Material, Scene

MAX_LIGHTS = 8  # a scene has at most 8 lights; light indices in profile files are 0..7


@dataclass(frozen=True)
class FrameContext:
    """What per-frame quantities are computed from: the scene, its camera matrices, the light count summed over."""

    scene: Scene
    view: np.ndarray
    projection: np.ndarray
    light_count: int


@dataclass(frozen=True)
class ObjectContext:
    """What per-object quantities are computed from: the object's model matrices and material."""

    model: np.ndarray
    model_it: np.ndarray
    material: Material


Compute = Callable[[FrameContext, ObjectContext | None, int | None], Any]
"""How a quantity is computed: (frame, object or None for per-frame ones, light index or None) -> value."""


@dataclass(frozen=True)
class Quantity:
    """One thing the grader can hand a shader. Light quantities are named `light[i].NAME`."""

    name: str
    types: tuple[str, ...]   # GLSL types a program may declare it as (the first is the natural one)
    scope: str               # "frame" (camera, lights) or "object" (model matrices, material)
    space: str               # "world", "eye", "object -> world", ... or "-" for colours and scalars
    doc: str
    compute: Compute = field(repr=False, compare=False)

    @property
    def per_light(self) -> bool:
        return self.name.startswith("light[i].")


_DARK_LIGHT = dict(position=(0.0, 0.0, 1.0, 0.0), ambient=(0.0, 0.0, 0.0), diffuse=(0.0, 0.0, 0.0),
                   specular=(0.0, 0.0, 0.0), spot_direction=(0.0, 0.0, -1.0), spot_cos_cutoff=-1.0,
                   spot_cos_inner=-1.0, spot_cutoff_deg=180.0, spot_exponent=0.0, attenuation=(1.0, 0.0, 0.0))


def _obj(o: ObjectContext | None) -> ObjectContext:
    if o is None:
        raise GraderError("a per-object quantity was computed without an object")
    return o


def _light(f: FrameContext, index: int | None) -> dict[str, Any]:
    """World-space values of the scene's light i, or a dark light past the scene's lights."""
    if index is None:
        raise GraderError("a light quantity was computed without a light index")
    i = index
    if i >= len(f.scene.lights):
        return _DARK_LIGHT
    light = f.scene.lights[i]
    return dict(position=light.position_w, ambient=light.ambient, diffuse=light.diffuse,
                specular=light.specular, spot_direction=light.spot_direction or (0.0, 0.0, -1.0),
                spot_cos_cutoff=light.spot_cos_cutoff, spot_cos_inner=light.spot_cos_inner,
                spot_cutoff_deg=light.spot_cutoff_deg if light.type == "spot" else 180.0,
                spot_exponent=light.spot_exponent, attenuation=light.attenuation)


def _a(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _it3(m: np.ndarray) -> np.ndarray:
    return np.linalg.inv(m[:3, :3]).T


def _mv(f: FrameContext, o: ObjectContext | None) -> np.ndarray:
    return f.view @ _obj(o).model


def _of_matrix(fn: Callable[[FrameContext, ObjectContext | None], np.ndarray], inverse: bool = False) -> Compute:
    if inverse:
        return lambda f, o, i: np.linalg.inv(fn(f, o))
    return lambda f, o, i: fn(f, o)


def _of_light(fn: Callable[[FrameContext, int | None], Any]) -> Compute:
    return lambda f, o, i: fn(f, i)


def _of_material(fn: Callable[[Material], Any]) -> Compute:
    return lambda f, o, i: fn(_obj(o).material)


def _build_vocabulary() -> dict[str, Quantity]:
    q: list[Quantity] = []

    def add(name: str, types: str, scope: str, space: str, doc: str,
            compute: Compute) -> None:
        q.append(Quantity(name, tuple(types.split("|")), scope, space, doc, compute))

    matrices: list[tuple[str, str, str, Callable[[FrameContext, ObjectContext | None], np.ndarray]]] = [
        ("model", "object", "object -> world", lambda f, o: _obj(o).model),
        ("view", "frame", "world -> eye", lambda f, o: f.view),
        ("projection", "frame", "eye -> clip", lambda f, o: f.projection),
        ("model_view", "object", "object -> eye", lambda f, o: _mv(f, o)),
        ("model_view_projection", "object", "object -> clip", lambda f, o: f.projection @ _mv(f, o)),
        ("view_projection", "frame", "world -> clip", lambda f, o: f.projection @ f.view),
    ]
    for name, scope, space, matrix in matrices:
        add(name, "mat4", scope, space, f"the {name.replace('_', '-')} matrix", _of_matrix(matrix))
        src, _, dst = space.partition(" -> ")
        add(f"{name}_inverse", "mat4", scope, f"{dst} -> {src}", f"inverse of `{name}`",
            _of_matrix(matrix, inverse=True))
    add("normal_matrix_world", "mat3", "object", "object -> world (normals)",
        "inverse transpose of the upper 3x3 of `model` (pv227's `model_it`)", lambda f, o, i: _obj(o).model_it)
    add("normal_matrix_eye", "mat3", "object", "object -> eye (normals)",
        "inverse transpose of the upper 3x3 of `model_view` (GLSL Cookbook's `NormalMatrix`)",
        lambda f, o, i: _it3(_mv(f, o)))
    add("view_inverse_transpose", "mat3", "frame", "world -> eye (normals)",
        "inverse transpose of the upper 3x3 of `view` (pv227's `view_it`)", lambda f, o, i: _it3(f.view))
    add("eye_position_world", "vec3", "frame", "world", "the camera position",
        lambda f, o, i: _a(f.scene.camera.eye))
    add("global_ambient", "vec3", "frame", "-", "global ambient colour", lambda f, o, i: _a(f.scene.global_ambient))
    add("light_count", "int", "frame", "-",
        "how many lights to sum over (the reference's count: all lights in multiple-light scenes, else 1)",
        lambda f, o, i: f.light_count)

    def eye_pos(f: FrameContext, i: int | None) -> np.ndarray:
        return f.view @ _a(_light(f, i)["position"])

    lights: list[tuple[str, str, str, str, Callable[[FrameContext, int | None], Any]]] = [
        ("position_world", "vec4|vec3", "world",
         "position, w = 1; directional lights: (direction towards the light, 0). As vec3: xyz only",
         lambda f, i: _a(_light(f, i)["position"])),
        ("position_eye", "vec4|vec3", "eye", "`position_world` transformed by `view`", eye_pos),
        ("direction_world", "vec3", "world",
         "direction towards a directional light (xyz of `position_world`: the position for other lights)",
         lambda f, i: _a(_light(f, i)["position"])[:3]),
        ("direction_eye", "vec3", "eye", "xyz of `position_eye`", lambda f, i: eye_pos(f, i)[:3]),
        ("ambient", "vec3", "-", "ambient colour", lambda f, i: _a(_light(f, i)["ambient"])),
        ("diffuse", "vec3", "-", "diffuse colour", lambda f, i: _a(_light(f, i)["diffuse"])),
        ("specular", "vec3", "-", "specular colour", lambda f, i: _a(_light(f, i)["specular"])),
        ("spot_direction_world", "vec3", "world", "where a spot points ((0, 0, -1) for other lights)",
         lambda f, i: _a(_light(f, i)["spot_direction"])),
        ("spot_direction_eye", "vec3", "eye", "`spot_direction_world` rotated by `view`",
         lambda f, i: f.view[:3, :3] @ _a(_light(f, i)["spot_direction"])),
        ("spot_cos_cutoff", "float", "-", "cosine of the cone's half-angle; -1 for lights that are not spots",
         lambda f, i: _light(f, i)["spot_cos_cutoff"]),
        ("spot_cos_inner", "float", "-", "cosine of the inner cone's half-angle (a smooth spot edge fades from it "
         "to `spot_cos_cutoff`); `spot_cos_cutoff` for a light without an inner cone, -1 for lights that are "
         "not spots", lambda f, i: _light(f, i)["spot_cos_inner"]),
        ("spot_cutoff_deg", "float", "-", "the cone's half-angle in degrees; 180 for lights that are not spots",
         lambda f, i: _light(f, i)["spot_cutoff_deg"]),
        ("spot_exponent", "float", "-", "spot fall-off exponent", lambda f, i: _light(f, i)["spot_exponent"]),
        ("attenuation", "vec3", "-", "(constant, linear, quadratic): 1 / (k0 + k1 d + k2 d^2)",
         lambda f, i: _a(_light(f, i)["attenuation"])),
        ("attenuation_constant", "float", "-", "k0", lambda f, i: _light(f, i)["attenuation"][0]),
        ("attenuation_linear", "float", "-", "k1", lambda f, i: _light(f, i)["attenuation"][1]),
        ("attenuation_quadratic", "float", "-", "k2", lambda f, i: _light(f, i)["attenuation"][2]),
    ]
    for name, types, space, doc, of_light in lights:
        add(f"light[i].{name}", types, "frame", space, doc, _of_light(of_light))
    materials: list[tuple[str, str, str, Callable[[Material], Any]]] = [
        ("ambient", "vec3", "ambient reflectance", lambda m: _a(m.ambient)),
        ("diffuse", "vec3", "diffuse reflectance", lambda m: _a(m.diffuse)),
        ("specular", "vec3", "specular reflectance", lambda m: _a(m.specular)),
        ("shininess", "float", "Phong exponent", lambda m: m.shininess),
        ("alpha", "float", "opacity (always 1)", lambda m: 1.0),
    ]
    for name, types, doc, of_material in materials:
        add(f"material.{name}", types, "object", "-", doc, _of_material(of_material))
    return {x.name: x for x in q}


VOCABULARY: dict[str, Quantity] = _build_vocabulary()

_LIGHT_REF = re.compile(r"^light\[(\{i\}|\d+)\]\.([a-z_]+)$")


def parse_quantity(text: str) -> tuple[Quantity, str | int | None]:
    """`"light[{i}].diffuse"` -> (Quantity light[i].diffuse, "{i}"); `"model"` -> (Quantity model, None).
    Raises KeyError with an explanation."""
    m = _LIGHT_REF.match(text)
    if m:
        q = VOCABULARY.get(f"light[i].{m.group(2)}")
        index: str | int | None = m.group(1) if m.group(1) == "{i}" else int(m.group(1))
    else:
        q, index = VOCABULARY.get(text), None
        if q is not None and q.per_light:
            q = None
    if q is None:
        names = [n.replace("light[i]", "light[{i}]") for n in VOCABULARY]
        close = difflib.get_close_matches(text, names, n=3)
        hint = f"did you mean {', '.join(repr(c) for c in close)}? " if close else ""
        raise KeyError(f"unknown quantity '{text}': {hint}the vocabulary is {', '.join(names)} "
                       f"(see docs/profiles.md)")
    return q, index


def adapt_value(value: Any, glsl_type: str) -> Any:
    """A quantity's value in the GLSL type a program declared (vec4 positions as vec3: xyz)."""
    if glsl_type == "vec3":
        arr = _a(value)
        return arr[:3]
    return value


def canonical_quantity(ref: str) -> str:
    """The vocabulary name behind a reference: `"light[{i}].diffuse"` -> `"light[i].diffuse"`."""
    q, _ = parse_quantity(ref.replace("{i}", "0"))
    return q.name
