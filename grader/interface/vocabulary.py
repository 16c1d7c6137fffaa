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
from grader.spec.scene import MAP_KINDS, Material, Scene, TextureSpec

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


@dataclass(frozen=True)
class TextureValue:
    """What a sampler quantity hands a program: the texels of a scene texture (`name`, `spec`; None: white)
    times `colour`. The binder uploads it (grader.engine.textures)."""

    name: str | None
    spec: TextureSpec | None
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __str__(self) -> str:
        colour = "(" + ", ".join(f"{c:g}" for c in self.colour) + ")"
        what = f"texture '{self.name}'" if self.name else "no texture (white)"
        return what if self.colour == (1.0, 1.0, 1.0) else f"{what} x {colour}"


SAMPLER_TYPES = ("sampler2D",)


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
    """World-space values of the scene's light i, or a dark light past the scene's lights (and before light 0,
    which an index offset such as `light[{i}-1]` can reach)."""
    if index is None:
        raise GraderError("a light quantity was computed without a light index")
    i = index
    if not 0 <= i < len(f.scene.lights):
        return _DARK_LIGHT
    light = f.scene.lights[i]
    return dict(position=light.position_w, ambient=light.ambient, diffuse=light.diffuse,
                specular=light.specular, spot_direction=light.spot_direction or (0.0, 0.0, -1.0),
                spot_cos_cutoff=light.spot_cos_cutoff, spot_cos_inner=light.spot_cos_inner,
                spot_cutoff_deg=light.spot_cutoff_deg if light.type == "spot" else 180.0,
                spot_exponent=light.spot_exponent, attenuation=light.attenuation)


def _a(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _pointing(f: FrameContext, i: int | None) -> np.ndarray:
    light = _light(f, i)
    if light["position"][3] == 0.0 and light is not _DARK_LIGHT:
        return -_a(light["position"])[:3]
    return _a(light["spot_direction"])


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
    add("global_ambient", "vec3|vec4", "frame", "-", "global ambient colour",
        lambda f, o, i: _a(f.scene.global_ambient))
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
        ("pointing_world", "vec3", "world",
         "where the light points: a directional light's direction of travel (-`direction_world`), a spot's axis "
         "(`spot_direction_world`); (0, 0, -1) for point lights (LearnOpenGL's `light.direction`)",
         lambda f, i: _pointing(f, i)),
        ("pointing_eye", "vec3", "eye", "`pointing_world` rotated by `view`",
         lambda f, i: f.view[:3, :3] @ _pointing(f, i)),
        ("ambient", "vec3|vec4", "-", "ambient colour", lambda f, i: _a(_light(f, i)["ambient"])),
        ("diffuse", "vec3|vec4", "-", "diffuse colour", lambda f, i: _a(_light(f, i)["diffuse"])),
        ("specular", "vec3|vec4", "-", "specular colour", lambda f, i: _a(_light(f, i)["specular"])),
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
        ("ambient", "vec3|vec4", "ambient reflectance", lambda m: _a(m.ambient)),
        ("diffuse", "vec3|vec4", "diffuse reflectance", lambda m: _a(m.diffuse)),
        ("specular", "vec3|vec4", "specular reflectance", lambda m: _a(m.specular)),
        ("shininess", "float", "Phong exponent", lambda m: m.shininess),
        ("alpha", "float", "opacity (always 1)", lambda m: 1.0),
    ]
    for name, types, doc, of_material in materials:
        add(f"material.{name}", types, "object", "-", doc, _of_material(of_material))

    def material_map(kind: str, coloured: bool) -> Compute:
        def compute(f: FrameContext, o: ObjectContext | None, i: int | None) -> TextureValue:
            material = _obj(o).material
            name = dict(zip(MAP_KINDS, material.maps, strict=True))[kind]
            colour = getattr(material, kind) if coloured else (1.0, 1.0, 1.0)
            r, g, b = (float(c) for c in colour)
            return TextureValue(name, f.scene.textures[name] if name else None, (r, g, b))
        return compute

    for kind in MAP_KINDS:
        add(f"material.{kind}_map", "sampler2D", "object", "texture",
            f"the material's {kind} map (white where it has none); the program multiplies by `material.{kind}`",
            material_map(kind, coloured=False))
        add(f"material.{kind}_colour_map", "sampler2D", "object", "texture",
            f"`material.{kind}` times the {kind} map (the colour alone where it has none): LearnOpenGL's "
            f"`sampler2D material.{kind}`", material_map(kind, coloured=True))
    return {x.name: x for x in q}


VOCABULARY: dict[str, Quantity] = _build_vocabulary()

# light[{i}], light[{i}+1], light[{i}-2], light[3], light[3+1]
_LIGHT_REF = re.compile(r"^light\[\s*(\{i\}|\d+)\s*(?:([+-])\s*(\d+)\s*)?\]\.([a-z_]+)$")
_SCALED = re.compile(r"^\s*(?P<neg>-)?\s*(?:(?P<k>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*\*\s*)?(?P<rest>\S.*?)\s*$")
SCALABLE_TYPES = frozenset({"float", "vec2", "vec3", "vec4"})
UNUSED = "unused"
"""The quantity of a name a program declares (and the compiler keeps active) but never reads: accepted, written
nothing (Mesa keeps every member of a struct uniform active once one member is read)."""


def split_scale(text: str) -> tuple[float, str]:
    """`"-direction_world"` -> (-1.0, "direction_world"); `"0.5 * material.diffuse"` -> (0.5, ...);
    `"model"` -> (1.0, "model")."""
    m = _SCALED.match(text)
    if not m:
        return 1.0, text.strip()
    scale = float(m.group("k")) if m.group("k") else 1.0
    return (-scale if m.group("neg") else scale), m.group("rest")


def light_index_text(base: str, sign: str | None, offset: str | None) -> str | int:
    """The index of a light reference: an int (`3`, `3+1` -> 4) or the symbolic `{i}` / `{i}+1` / `{i}-1`."""
    k = 0 if offset is None else (int(offset) if sign == "+" else -int(offset))
    if base == "{i}":
        return "{i}" if k == 0 else f"{{i}}{k:+d}"
    return int(base) + k


def parse_quantity(text: str) -> tuple[Quantity, str | int | None]:
    """`"light[{i}].diffuse"` -> (Quantity light[i].diffuse, "{i}"); `"light[{i}+1].diffuse"` -> (.., "{i}+1");
    `"light[2+1].diffuse"` -> (.., 3); `"model"` -> (Quantity model, None). Raises KeyError with an explanation."""
    m = _LIGHT_REF.match(text.strip())
    if m:
        q = VOCABULARY.get(f"light[i].{m.group(4)}")
        index: str | int | None = light_index_text(m.group(1), m.group(2), m.group(3))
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


@dataclass(frozen=True)
class Ref:
    """One quantity a name receives: the quantity, its light index (None: not a light quantity) and a scale
    (-1 for a negated one, e.g. a direction of travel `-light[0].direction_world`)."""

    quantity: Quantity
    index: int | None = None
    scale: float = 1.0

    @property
    def text(self) -> str:
        name = self.quantity.name if self.index is None else self.quantity.name.replace("[i]", f"[{self.index}]")
        if self.scale == 1.0:
            return name
        return f"-{name}" if self.scale == -1.0 else f"{self.scale:g} * {name}"

    def value(self, frame: FrameContext, obj: ObjectContext | None, glsl_type: str) -> Any:
        value = self.quantity.compute(frame, obj, self.index)
        if self.scale != 1.0:
            value = _a(value) * self.scale
        return adapt_value(value, glsl_type)


def parse_ref(text: str) -> tuple[Quantity, str | int | None, float]:
    """A quantity reference as a profile writes it, with an optional sign or factor: `"-direction_world"`,
    `"0.5 * material.specular"`. Raises KeyError with an explanation."""
    scale, rest = split_scale(text)
    q, index = parse_quantity(rest)
    if scale != 1.0 and not set(q.types) <= SCALABLE_TYPES:
        raise KeyError(f"'{text}' scales '{q.name}', which is {' or '.join(q.types)}: only float and vector "
                       f"quantities can be negated or scaled")
    return q, index, scale


def resolve_ref(text: str) -> Ref:
    """The Ref of a reference whose light index is a number (`{i}` already filled in)."""
    q, index, scale = parse_ref(text)
    if isinstance(index, str):
        raise KeyError(f"'{text}' still has a symbolic light index")
    return Ref(q, index, scale)


def fill_index(text: str, i: int | str) -> str:
    """`text` with `{i}` replaced by light index `i`, offsets evaluated: ("light[{i}+1].x", 2) -> "light[3].x"."""
    def sub(m: re.Match[str]) -> str:
        k = int(m.group(1).replace(" ", "")) if m.group(1) else 0
        return f"[{int(i) + k}]"
    return re.sub(r"\[\s*\{i\}\s*([+-]\s*\d+)?\s*\]", sub, text)


_CONSTANT_TYPES = {bool: ("bool", "int", "uint", "float"), int: ("int", "uint", "float", "bool"),
                   float: ("float",)}


def constant_quantity(value: Any) -> Quantity:
    """A quantity that is always `value` (a profile's constant: `blinn = true`, `ambientStrength = 0.1`): a bool,
    an int, a float, a list of 2 to 4 numbers (a vector) or of 2 to 4 such lists (a matrix's columns).
    Raises ValueError if `value` is none of these."""
    def vector_types(n: int, items: list[Any]) -> tuple[str, ...]:
        if all(isinstance(x, bool) for x in items):
            return (f"bvec{n}", f"ivec{n}", f"vec{n}")
        if all(isinstance(x, int) and not isinstance(x, bool) for x in items):
            return (f"ivec{n}", f"uvec{n}", f"vec{n}")
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in items):
            return (f"vec{n}",)
        raise ValueError("a vector constant's components must all be numbers (or all booleans)")

    if isinstance(value, (bool, int, float)):
        types = _CONSTANT_TYPES[type(value)]
        stored: Any = value
    elif isinstance(value, list) and 2 <= len(value) <= 4 and all(isinstance(c, list) for c in value):
        rows = {len(c) for c in value}
        if len(rows) != 1 or not 2 <= next(iter(rows)) <= 4 or any(
                isinstance(x, bool) or not isinstance(x, (int, float)) for c in value for x in c):
            raise ValueError("a matrix constant is a list of 2 to 4 columns, each a list of 2 to 4 numbers")
        cols, r = len(value), next(iter(rows))
        types = (f"mat{cols}",) if cols == r else (f"mat{cols}x{r}",)
        stored = np.asarray(value, dtype=np.float64).T  # columns as written -> M[row, col]
    elif isinstance(value, list) and 2 <= len(value) <= 4:
        types = vector_types(len(value), value)
        stored = value
    else:
        raise ValueError(f"a constant is a bool, an int, a float, a vector (2 to 4 numbers) or a matrix "
                         f"(2 to 4 columns), not {value!r}")
    text = "true" if value is True else "false" if value is False else repr(value)
    return Quantity(f"constant {text}", types, "frame", "-", "a value fixed by the profile",
                    lambda f, o, i: stored)


def adapt_value(value: Any, glsl_type: str) -> Any:
    """A quantity's value in the GLSL type a program declared: vec4 positions as vec3: xyz; RGB colours as vec4:
    alpha 1."""
    if glsl_type == "vec3":
        arr = _a(value)
        return arr[:3]
    if glsl_type == "vec4":
        arr = _a(value)
        return np.append(arr, 1.0) if arr.shape == (3,) else arr
    return value


def canonical_quantity(ref: str) -> str:
    """The vocabulary name behind a reference: `"light[{i}].diffuse"` -> `"light[i].diffuse"`,
    `"-light[{i}+1].direction_world"` -> `"light[i].direction_world"`."""
    q, _, _ = parse_ref(fill_index(ref, 0))
    return q.name


def scene_field(ref: Ref, object_index: int | None, object_name: str = "") -> str:
    """Where a scene file writes the value behind `ref` (for an instructor's error message)."""
    name = ref.quantity.name
    if ref.quantity.per_light:
        member = name.removeprefix("light[i].")
        for prefix, written in (("position", "position (or to_light)"), ("direction", "to_light"),
                                ("spot_direction", "spot_direction"), ("spot_c", "spot_cutoff_deg"),
                                ("attenuation", "attenuation")):
            if member.startswith(prefix):
                member = written
                break
        return f"lights[{ref.index}].{member}"
    if name.startswith("material."):
        where = f"objects[{object_index}]" + (f" ({object_name})" if object_name else "")
        if name.endswith("_colour_map"):
            kind = name.removeprefix("material.").removesuffix("_colour_map")
            return f"{where}.material.{kind} and {kind}_map"
        return f"{where}.{name}"
    return {"eye_position_world": "camera.eye"}.get(name, name)
