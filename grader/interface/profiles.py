"""Interface profiles: how scene data reaches a student's shader.

A profile is a TOML file (built-in ones live in `profiles/`, see docs/profiles.md) that maps the names in
a student's program -- vertex inputs, the fragment output, plain uniforms, struct members, array elements
and std140 uniform-block members -- to a fixed vocabulary of *quantities* (`VOCABULARY`): matrices, eye
position, light and material terms, each with a GLSL type and a space.

    profile = load_profile("pv227")                     # built-in name, or a path to a .toml file
    binder = profile.binder(ctx, program, vertex_source=vs, fragment_source=fs)   # checks the program
    binder.bind_scene(scene, size)                      # per frame: camera, lights
    renderer.draw_objects(scene, program, binder, attributes=profile.attribute_names)  # per object
    binder.release()

`Profile.binder` checks the linked program against the profile and raises `ProfileError` listing every
problem: a missing input or output, a missing or differently laid out uniform block, a uniform whose type
does not match its quantity, and a uniform (or block, or input) the profile does not know. A uniform the
profile knows but the program does not use is fine (compilers drop unused ones).

Sources are optional but recommended: the compiler also drops inputs, outputs and blocks that are declared
but unused, and only the source can tell "declared but unused" (fine) from "missing" (an error). Without
sources a missing normal input or block is reported only when the program has an unknown one instead (a
misspelt name); a missing position input or output is always reported.
"""

from __future__ import annotations

import ctypes
import difflib
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import moderngl
import numpy as np

from grader.core.errors import GraderError, InputError
from grader.core.resources import data_dir
from grader.core.tomlfile import read_toml
from grader.engine.geometry import ObjectGeometry
from grader.engine.rawgl import gl_functions
from grader.engine.render import scene_matrices
from grader.interface import std140
from grader.spec.scene import Material, Scene, SceneObject, active_light_count

PROFILES_DIR = data_dir("profiles")
DEFAULT_PROFILE = "pv227"
MAX_LIGHTS = 8  # a scene has at most 8 lights; light indices in profile files are 0..7


class ProfileError(InputError):
    """A profile file is malformed, or a program does not match its profile. `problems` lists each issue."""

    def __init__(self, message: str, *, problems: Sequence[str] = (), file: str | None = None,
                 field: str | None = None, line: int | None = None) -> None:
        self.problems = list(problems)
        super().__init__(message, file=file, field=field, line=line)


# =========================================================================== vocabulary


@dataclass(frozen=True)
class _Frame:
    scene: Scene
    view: np.ndarray
    projection: np.ndarray
    light_count: int


@dataclass(frozen=True)
class _Object:
    model: np.ndarray
    model_it: np.ndarray
    material: Material


@dataclass(frozen=True)
class Quantity:
    """One thing the grader can hand a shader. Light quantities are named `light[i].NAME`."""

    name: str
    types: tuple[str, ...]   # GLSL types a program may declare it as (the first is the natural one)
    scope: str               # "frame" (camera, lights) or "object" (model matrices, material)
    space: str               # "world", "eye", "object -> world", ... or "-" for colours and scalars
    doc: str
    compute: Callable[[_Frame, _Object | None, int | None], object] = field(repr=False, compare=False)

    @property
    def per_light(self) -> bool:
        return self.name.startswith("light[i].")


_DARK_LIGHT = dict(position=(0.0, 0.0, 1.0, 0.0), ambient=(0.0, 0.0, 0.0), diffuse=(0.0, 0.0, 0.0),
                   specular=(0.0, 0.0, 0.0), spot_direction=(0.0, 0.0, -1.0), spot_cos_cutoff=-1.0,
                   spot_cutoff_deg=180.0, spot_exponent=0.0, attenuation=(1.0, 0.0, 0.0))


def _light(f: _Frame, i: int) -> dict:
    """World-space values of the scene's light i, or a dark light past the scene's lights."""
    if i >= len(f.scene.lights):
        return _DARK_LIGHT
    light = f.scene.lights[i]
    return dict(position=light.position_w, ambient=light.ambient, diffuse=light.diffuse,
                specular=light.specular, spot_direction=light.spot_direction or (0.0, 0.0, -1.0),
                spot_cos_cutoff=light.spot_cos_cutoff,
                spot_cutoff_deg=light.spot_cutoff_deg if light.type == "spot" else 180.0,
                spot_exponent=light.spot_exponent, attenuation=light.attenuation)


def _a(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _it3(m: np.ndarray) -> np.ndarray:
    return np.linalg.inv(m[:3, :3]).T


def _mv(f: _Frame, o: _Object) -> np.ndarray:
    return f.view @ o.model


def _build_vocabulary() -> dict[str, Quantity]:
    q: list[Quantity] = []

    def add(name, types, scope, space, doc, compute):
        q.append(Quantity(name, tuple(types.split("|")), scope, space, doc, compute))

    inv = np.linalg.inv
    matrices = [
        ("model", "object", "object -> world", lambda f, o: o.model),
        ("view", "frame", "world -> eye", lambda f, o: f.view),
        ("projection", "frame", "eye -> clip", lambda f, o: f.projection),
        ("model_view", "object", "object -> eye", lambda f, o: _mv(f, o)),
        ("model_view_projection", "object", "object -> clip", lambda f, o: f.projection @ _mv(f, o)),
        ("view_projection", "frame", "world -> clip", lambda f, o: f.projection @ f.view),
    ]
    for name, scope, space, fn in matrices:
        add(name, "mat4", scope, space, f"the {name.replace('_', '-')} matrix", lambda f, o, i, fn=fn: fn(f, o))
        src, _, dst = space.partition(" -> ")
        add(f"{name}_inverse", "mat4", scope, f"{dst} -> {src}", f"inverse of `{name}`",
            lambda f, o, i, fn=fn: inv(fn(f, o)))
    add("normal_matrix_world", "mat3", "object", "object -> world (normals)",
        "inverse transpose of the upper 3x3 of `model` (pv227's `model_it`)", lambda f, o, i: o.model_it)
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

    def eye_pos(f, i):
        return f.view @ _a(_light(f, i)["position"])

    lights = [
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
        ("spot_cutoff_deg", "float", "-", "the cone's half-angle in degrees; 180 for lights that are not spots",
         lambda f, i: _light(f, i)["spot_cutoff_deg"]),
        ("spot_exponent", "float", "-", "spot fall-off exponent", lambda f, i: _light(f, i)["spot_exponent"]),
        ("attenuation", "vec3", "-", "(constant, linear, quadratic): 1 / (k0 + k1 d + k2 d^2)",
         lambda f, i: _a(_light(f, i)["attenuation"])),
        ("attenuation_constant", "float", "-", "k0", lambda f, i: _light(f, i)["attenuation"][0]),
        ("attenuation_linear", "float", "-", "k1", lambda f, i: _light(f, i)["attenuation"][1]),
        ("attenuation_quadratic", "float", "-", "k2", lambda f, i: _light(f, i)["attenuation"][2]),
    ]
    for name, types, space, doc, fn in lights:
        add(f"light[i].{name}", types, "frame", space, doc, lambda f, o, i, fn=fn: fn(f, i))
    for name, types, doc, fn in [
        ("ambient", "vec3", "ambient reflectance", lambda m: _a(m.ambient)),
        ("diffuse", "vec3", "diffuse reflectance", lambda m: _a(m.diffuse)),
        ("specular", "vec3", "specular reflectance", lambda m: _a(m.specular)),
        ("shininess", "float", "Phong exponent", lambda m: m.shininess),
        ("alpha", "float", "opacity (always 1)", lambda m: 1.0),
    ]:
        add(f"material.{name}", types, "object", "-", doc, lambda f, o, i, fn=fn: fn(o.material))
    return {x.name: x for x in q}


VOCABULARY: dict[str, Quantity] = _build_vocabulary()

_LIGHT_REF = re.compile(r"^light\[(\{i\}|\d+)\]\.([a-z_]+)$")


def _parse_quantity(text: str) -> tuple[Quantity, str | int | None]:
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


def _adapt(value, glsl_type: str):
    """A quantity's value in the GLSL type a program declared (vec4 positions as vec3: xyz)."""
    if glsl_type == "vec3":
        arr = _a(value)
        return arr[:3]
    return value


# =========================================================================== profile files

_NAME = r"[A-Za-z_]\w*"
_UNIFORM_KEY = re.compile(rf"^{_NAME}(?:\[(?:\d+|\{{i\}})\])?(?:\.{_NAME}(?:\[(?:\d+|\{{i\}})\])?)*$")
_TOP_KEYS = ("name", "description", "glsl_version", "attributes", "output", "uniforms", "blocks", "structs")
ROLES = ("position", "normal")
_ROLE_TYPES = {"position": ("vec3", "vec4"), "normal": ("vec3",)}


@dataclass(frozen=True)
class AttributeSpec:
    role: str                 # "position" | "normal"
    name: str
    location: int | None      # None: any location
    types: tuple[str, ...]

    def decl(self) -> str:
        loc = "" if self.location is None else f"layout(location = {self.location}) "
        return f"{loc}in {self.types[-1]} {self.name};"


@dataclass(frozen=True)
class OutputSpec:
    name: str
    location: int | None

    def decl(self) -> str:
        loc = "" if self.location is None else f"layout(location = {self.location}) "
        return f"{loc}out vec4 {self.name};"


@dataclass(frozen=True)
class UniformSpec:
    key: str                  # GLSL name, `{i}` standing for a light index
    quantity: str             # vocabulary reference, `{i}` where the key has it
    regex: re.Pattern = field(repr=False, compare=False)

    def match(self, glsl_name: str) -> str | None:
        """The quantity reference (index filled in) if `glsl_name` is this entry's, else None."""
        m = self.regex.fullmatch(glsl_name)
        if not m:
            return None
        return self.quantity.replace("{i}", m.group("i")) if "i" in m.groupdict() else self.quantity

    @property
    def display(self) -> str:
        return self.key.replace("{i}", "i")


@dataclass(frozen=True)
class MemberSpec:
    type: str                 # as written, e.g. "PhongLight[8]"
    name: str
    quantity: str | None      # leaf: vocabulary reference; struct: prefix; None: padding / no prefix


@dataclass(frozen=True)
class BlockLeaf:
    leaf: std140.Leaf
    quantities: tuple[tuple[Quantity, int | None] | None, ...]  # one per array element; None: padding


@dataclass(frozen=True)
class BlockSpec:
    name: str
    binding: int
    members: tuple[MemberSpec, ...]
    fields: tuple[std140.Field, ...]
    end: int                  # std140: end of the last member
    leaves: tuple[BlockLeaf, ...]
    declaration: str          # GLSL declaring it, for messages

    @property
    def size(self) -> int:
        return std140.block_size(self.end)

    @property
    def scope(self) -> str:
        per_object = any(q is not None and q[0].scope == "object" for b in self.leaves for q in b.quantities)
        return "object" if per_object else "frame"


def _err(msg: str, file: str, field_: str | None = None) -> ProfileError:
    return ProfileError(msg, file=file, field=field_)


def _expect(value, kind, what: str, file: str, fld: str):
    if kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, kind)
    if not ok:
        names = {str: "a string", int: "an integer", dict: "a table", list: "an array"}
        raise _err(f"{what} must be {names.get(kind, kind.__name__)}, not {type(value).__name__} "
                   f"({value!r})", file, fld)
    return value


def _check_keys(table: dict, allowed: Sequence[str], file: str, fld: str | None, required: Sequence[str] = ()):
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            where = f"{fld}.{key}" if fld else str(key)
            raise _err(f"unknown key '{key}'{hint}; allowed here: {', '.join(allowed)}", file, where)
    for key in required:
        if key not in table:
            raise _err(f"missing required key '{key}'", file, f"{fld}.{key}" if fld else key)


def _check_ref(text: str, types: Sequence[str] | None, file: str, fld: str, *, indexed: bool
               ) -> tuple[Quantity, str | int | None]:
    try:
        q, index = _parse_quantity(text)
    except KeyError as exc:
        raise _err(exc.args[0], file, fld) from None
    if isinstance(index, int) and not 0 <= index < MAX_LIGHTS:
        raise _err(f"light index {index} in '{text}' is out of range 0..{MAX_LIGHTS - 1}", file, fld)
    if indexed and index != "{i}":
        raise _err(f"'{text}' needs the light index '{{i}}' (its name or array has one)", file, fld)
    if not indexed and index == "{i}":
        raise _err(f"'{text}' uses '{{i}}' but its GLSL name has no '[{{i}}]' (nor an array around it)", file, fld)
    if types is not None:
        bad = [t for t in types if t not in q.types]
        if bad:
            raise _err(f"type {bad[0]} does not fit quantity '{q.name}', which is {' or '.join(q.types)}",
                       file, fld)
    return q, index


def _parse_members(raw, file: str, fld: str) -> tuple[MemberSpec, ...]:
    _expect(raw, list, "members", file, fld)
    if not raw:
        raise _err("must list at least one member", file, fld)
    out, seen = [], set()
    for k, m in enumerate(raw):
        mf = f"{fld}[{k}]"
        _expect(m, dict, "a member", file, mf)
        _check_keys(m, ("type", "name", "quantity"), file, mf, required=("type", "name"))
        type_ = _expect(m["type"], str, "type", file, f"{mf}.type")
        name = _expect(m["name"], str, "name", file, f"{mf}.name")
        if not re.fullmatch(_NAME, name):
            raise _err(f"'{name}' is not a GLSL identifier", file, f"{mf}.name")
        if name in seen:
            raise _err(f"member '{name}' declared twice", file, f"{mf}.name")
        seen.add(name)
        try:
            std140.parse_type(type_)
        except std140.LayoutError as exc:
            raise _err(str(exc), file, f"{mf}.type") from None
        quantity = m.get("quantity")
        if quantity is not None:
            _expect(quantity, str, "quantity", file, f"{mf}.quantity")
        out.append(MemberSpec(type_, name, quantity))
    return tuple(out)


def _resolve_block(members: tuple[MemberSpec, ...], structs: dict[str, tuple[MemberSpec, ...]],
                   file: str, fld: str) -> tuple[list[std140.Field], int, list[BlockLeaf]]:
    pairs = {s: [(m.type, m.name) for m in ms] for s, ms in structs.items()}
    try:
        fields, end = std140.layout([(m.type, m.name) for m in members], pairs)
    except std140.LayoutError as exc:
        raise _err(str(exc), file, fld) from None

    # Check every member's quantity once (with a symbolic index), naming the member that is wrong.
    def check(specs: tuple[MemberSpec, ...], prefix: str, indexed: bool, where: str, depth: int) -> None:
        if depth > 8:
            raise _err("structs nest too deep", file, where)
        for k, spec in enumerate(specs):
            mf = f"{where}[{k}] ({spec.name})"
            base, count = std140.parse_type(spec.type)
            if count is not None and indexed:
                raise _err("arrays nested in arrays are not supported", file, mf)
            inner_indexed = indexed or count is not None
            part = spec.quantity or ""
            full = f"{prefix}.{part}" if prefix and part else prefix or part
            if base in std140.BASIC_TYPES:
                if spec.quantity is None:
                    continue  # padding: written as zeros
                _check_ref(full, [base], file, f"{mf}.quantity", indexed=inner_indexed)
            else:
                if full and not re.fullmatch(r"light\[(\{i\}|\d+)\]|material", full):
                    raise _err(f"'{full}' is not a struct prefix: a struct member's quantity is 'light[{{i}}]', "
                               f"'light[N]' or 'material' (its members name the rest), or left out",
                               file, f"{mf}.quantity")
                check(structs[base], full, inner_indexed, f"structs.{base}", depth + 1)

    check(members, "", False, f"{fld}.members", 0)

    def quantity_of(path: tuple[tuple[str, int | None], ...]) -> list[tuple[Quantity, int | None] | None]:
        specs, text, count = members, "", None
        for member_name, index in path:
            spec = next(s for s in specs if s.name == member_name)
            base, n = std140.parse_type(spec.type)
            part = spec.quantity or ""
            if spec.quantity is None and base in std140.BASIC_TYPES:
                return [None] * (n or 1)
            if index is not None:
                part = part.replace("{i}", str(index))
                text = text.replace("{i}", str(index))
            text = f"{text}.{part}" if text and part else text or part
            if base in std140.BASIC_TYPES:
                count = n
            else:
                specs = structs[base]
        if count is None:
            q, idx = _parse_quantity(text)
            return [(q, idx if isinstance(idx, int) else None)]
        out = []
        for k in range(count):
            q, idx = _parse_quantity(text.replace("{i}", str(k)))
            out.append((q, idx))
        return out

    leaves = [BlockLeaf(leaf, tuple(quantity_of(leaf.field_path))) for leaf in std140.leaves(fields)]
    return fields, end, leaves


@dataclass(frozen=True)
class Profile:
    name: str
    description: str
    glsl_version: int | None
    path: Path | None
    attributes: dict[str, AttributeSpec]
    output: OutputSpec
    uniforms: tuple[UniformSpec, ...]
    blocks: tuple[BlockSpec, ...]
    structs: dict[str, tuple[MemberSpec, ...]]
    raw: dict = field(default_factory=dict, compare=False, repr=False)  # the parsed file, for pickling

    def __reduce__(self):
        """Pickled as its file's data (quantities hold functions), re-validated on load: sandbox workers get it."""
        return _unpickle_profile, (self.raw, self.name, self.path)

    @property
    def attribute_names(self) -> tuple[str, str]:
        """(position input name, normal input name), as `Renderer.draw_objects(attributes=...)` wants."""
        return self.attributes["position"].name, self.attributes["normal"].name

    @property
    def output_name(self) -> str:
        return self.output.name

    def resolve_uniform(self, glsl_name: str) -> tuple[Quantity, int | None] | None:
        """The quantity (and light index) behind a GLSL uniform name, or None if the profile lacks it."""
        for spec in sorted(self.uniforms, key=lambda s: "{i}" in s.key):  # exact names first
            ref = spec.match(glsl_name)
            if ref is not None:
                q, index = _parse_quantity(ref)
                return q, index if isinstance(index, int) else None
        return None

    def offers(self) -> str:
        """A one-line summary of the names the profile gives a program (for error messages)."""
        parts = [f"{u.display} ({'|'.join(VOCABULARY[_canonical(u.quantity)].types)})" for u in self.uniforms]
        blocks = [f"block {b.name} (binding {b.binding})" for b in self.blocks]
        return ", ".join(parts + blocks) or "nothing"

    def check(self, ctx: moderngl.Context, program: moderngl.Program, *, vertex_source: str | None = None,
              fragment_source: str | None = None) -> list[str]:
        """Every way `program` does not match this profile (empty if it matches)."""
        return _Analysis(self, ctx, program, vertex_source, fragment_source).problems

    def binder(self, ctx: moderngl.Context, program: moderngl.Program, *, vertex_source: str | None = None,
               fragment_source: str | None = None) -> "Binder":
        """A binder for `program`; raises ProfileError naming every mismatch with the profile."""
        analysis = _Analysis(self, ctx, program, vertex_source, fragment_source)
        if analysis.problems:
            raise ProfileError(
                f"the program compiles but does not match the course's interface (profile '{self.name}'):\n"
                + "\n".join(f"  - {p}" for p in analysis.problems), problems=analysis.problems)
        return Binder(self, ctx, program, analysis)

    def notes(self, ctx: moderngl.Context, program: moderngl.Program, *, vertex_source: str | None = None,
              fragment_source: str | None = None) -> list[str]:
        """What the profile accepts from `program` but a student should know (a renamed fragment output)."""
        return _Analysis(self, ctx, program, vertex_source, fragment_source).notes


def profiles_that_bind(ctx: moderngl.Context, program: moderngl.Program, *, vertex_source: str | None = None,
                       fragment_source: str | None = None, besides: str | None = None) -> list[str]:
    """The built-in profiles (by name, builtin_profile_paths' order) `program` matches, other than `besides`."""
    out = []
    for name in builtin_profile_paths():
        if name == besides:
            continue
        profile = load_profile(name)
        if profile.name != besides and not profile.check(ctx, program, vertex_source=vertex_source,
                                                         fragment_source=fragment_source):
            out.append(name)
    return out


CLOSE_NAME_CUTOFF = 0.7
"""difflib ratio a uniform's member name (the part after the last '.', indices dropped, case-insensitive) must
reach against a profile's to be suggested: 'light_dir' for 'lightDir' (0.94), not 'light.linear' (0.43)."""


def _member_name(name: str) -> str:
    return re.sub(r"\[[^\]]*\]", "", name).rsplit(".", 1)[-1].lower()


def close_names(name: str, candidates: Sequence[str], n: int = 2) -> list[str]:
    """The `candidates` close to `name` by member name (CLOSE_NAME_CUTOFF), best first; ties by the whole name
    (indices as [i])."""
    member, whole = _member_name(name), re.sub(r"\[\d+\]", "[i]", name).lower()
    scored = []
    for c in candidates:
        ratio = difflib.SequenceMatcher(None, member, _member_name(c)).ratio()
        if ratio >= CLOSE_NAME_CUTOFF:
            scored.append((-ratio, -difflib.SequenceMatcher(None, whole, c.lower()).ratio(), c))
    return [c for *_, c in sorted(scored)[:n]]


def _canonical(ref: str) -> str:
    q, _ = _parse_quantity(ref.replace("{i}", "0"))
    return q.name


def parse_profile(data: dict, *, source: str = "<profile>", default_name: str = "profile") -> Profile:
    """Validate a parsed profile file; every problem is a ProfileError naming `source` and the field."""
    f = source
    _check_keys(data, _TOP_KEYS, f, None, required=("attributes", "output"))
    name = _expect(data.get("name", default_name), str, "name", f, "name")
    description = _expect(data.get("description", ""), str, "description", f, "description")
    glsl_version = data.get("glsl_version")
    if glsl_version is not None:
        _expect(glsl_version, int, "glsl_version", f, "glsl_version")

    attrs_raw = _expect(data["attributes"], dict, "[attributes]", f, "attributes")
    _check_keys(attrs_raw, ROLES, f, "attributes", required=ROLES)
    attributes = {}
    for role in ROLES:
        fld = f"attributes.{role}"
        a = _expect(attrs_raw[role], dict, fld, f, fld)
        _check_keys(a, ("name", "location", "type"), f, fld, required=("name",))
        aname = _expect(a["name"], str, "name", f, f"{fld}.name")
        location = a.get("location")
        if location is not None and _expect(location, int, "location", f, f"{fld}.location") < 0:
            raise _err("location must be >= 0", f, f"{fld}.location")
        types = a.get("type", list(_ROLE_TYPES[role]))
        types = [types] if isinstance(types, str) else _expect(types, list, "type", f, f"{fld}.type")
        for t in types:
            if t not in _ROLE_TYPES[role]:
                raise _err(f"the {role} input can be {' or '.join(_ROLE_TYPES[role])}, not {t!r}", f, f"{fld}.type")
        attributes[role] = AttributeSpec(role, aname, location, tuple(types))
    if attributes["position"].name == attributes["normal"].name:
        raise _err("position and normal inputs need different names", f, "attributes")

    out_raw = _expect(data["output"], dict, "[output]", f, "output")
    _check_keys(out_raw, ("name", "location"), f, "output", required=("name",))
    out_loc = out_raw.get("location")
    if out_loc is not None:
        _expect(out_loc, int, "location", f, "output.location")
    output = OutputSpec(_expect(out_raw["name"], str, "name", f, "output.name"), out_loc)

    uniforms = []
    for key, ref in _expect(data.get("uniforms", {}), dict, "[uniforms]", f, "uniforms").items():
        fld = f"uniforms.{key}"
        if not _UNIFORM_KEY.match(key) or key.count("{i}") > 1:
            raise _err(f"'{key}' is not a GLSL uniform name (identifiers, '.', and [N] or one [{{i}}])", f, fld)
        _expect(ref, str, "a quantity", f, fld)
        _check_ref(ref, None, f, fld, indexed="{i}" in key)
        regex = re.compile(re.escape(key).replace(re.escape("{i}"), r"(?P<i>\d+)"))
        uniforms.append(UniformSpec(key, ref, regex))

    structs: dict[str, tuple[MemberSpec, ...]] = {}
    for sname, members in _expect(data.get("structs", {}), dict, "[structs]", f, "structs").items():
        if not re.fullmatch(_NAME, sname) or sname in std140.BASIC_TYPES:
            raise _err(f"'{sname}' is not a valid struct name", f, f"structs.{sname}")
        structs[sname] = _parse_members(members, f, f"structs.{sname}")

    blocks = []
    bindings: dict[int, str] = {}
    for k, b in enumerate(_expect(data.get("blocks", []), list, "[[blocks]]", f, "blocks")):
        fld = f"blocks[{k}]"
        _expect(b, dict, "a block", f, fld)
        _check_keys(b, ("name", "binding", "layout", "members"), f, fld, required=("name", "binding", "members"))
        bname = _expect(b["name"], str, "name", f, f"{fld}.name")
        if not re.fullmatch(_NAME, bname):
            raise _err(f"'{bname}' is not a GLSL identifier", f, f"{fld}.name")
        fld = f"blocks[{k}] ({bname})"
        binding = _expect(b["binding"], int, "binding", f, f"{fld}.binding")
        if binding < 0:
            raise _err("binding must be >= 0", f, f"{fld}.binding")
        if binding in bindings:
            raise _err(f"binding {binding} is already used by block {bindings[binding]}", f, f"{fld}.binding")
        bindings[binding] = bname
        if b.get("layout", "std140") != "std140":
            raise _err(f"layout must be \"std140\", not {b['layout']!r}", f, f"{fld}.layout")
        members = _parse_members(b["members"], f, f"{fld}.members")
        fields, end, leaves = _resolve_block(members, structs, f, fld)
        pairs = {s: [(m.type, m.name) for m in ms] for s, ms in structs.items()}
        blocks.append(BlockSpec(bname, binding, members, tuple(fields), end, tuple(leaves),
                                std140.declaration(bname, fields, binding=binding, structs=pairs)))
    if len({b.name for b in blocks}) != len(blocks):
        raise _err("two blocks share a name", f, "blocks")
    return Profile(name, description, glsl_version, None, attributes, output, tuple(uniforms), tuple(blocks),
                   structs, data)


def _unpickle_profile(raw: dict, name: str, path: Path | None) -> "Profile":
    profile = parse_profile(raw, source=str(path or name), default_name=name)
    return Profile(**{**profile.__dict__, "path": path})


def load_profile_file(path: str | Path) -> Profile:
    path = Path(path)
    data = read_toml(path, ProfileError, "profile")
    profile = parse_profile(data, source=str(path), default_name=path.stem)
    return Profile(**{**profile.__dict__, "path": path})


def builtin_profile_paths() -> dict[str, Path]:
    """Built-in profiles by name: `profiles/NAME.toml`, and `profiles/examples/NAME.toml` as `examples/NAME`."""
    out = {p.stem: p for p in sorted(PROFILES_DIR.glob("*.toml"))}
    out.update({f"examples/{p.stem}": p for p in sorted((PROFILES_DIR / "examples").glob("*.toml"))})
    return out


def load_profile(name_or_path: str | Path = DEFAULT_PROFILE) -> Profile:
    """A built-in profile by name (`pv227`, `uniforms`, `examples/cookbook`, ...), else a profile file."""
    builtins = builtin_profile_paths()
    key = str(name_or_path)
    if key in builtins:
        return load_profile_file(builtins[key])
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        return load_profile_file(path)
    raise ProfileError(f"unknown profile '{key}': not a built-in profile ({', '.join(builtins)}) nor a file")


# =========================================================================== checking programs

_GL_TYPES = {
    0x1406: "float", 0x8B50: "vec2", 0x8B51: "vec3", 0x8B52: "vec4",
    0x1404: "int", 0x8B53: "ivec2", 0x8B54: "ivec3", 0x8B55: "ivec4",
    0x1405: "uint", 0x8DC6: "uvec2", 0x8DC7: "uvec3", 0x8DC8: "uvec4",
    0x8B56: "bool", 0x8B57: "bvec2", 0x8B58: "bvec3", 0x8B59: "bvec4",
    0x8B5A: "mat2", 0x8B5B: "mat3", 0x8B5C: "mat4",
    0x8B65: "mat2x3", 0x8B66: "mat2x4", 0x8B67: "mat3x2", 0x8B68: "mat3x4", 0x8B69: "mat4x2", 0x8B6A: "mat4x3",
    0x140A: "double", 0x8FFC: "dvec2", 0x8FFD: "dvec3", 0x8FFE: "dvec4",
    0x8B5D: "sampler1D", 0x8B5E: "sampler2D", 0x8B5F: "sampler3D", 0x8B60: "samplerCube",
}


def glsl_type_name(gl_type: int) -> str:
    return _GL_TYPES.get(gl_type, f"GL type 0x{gl_type:04X}")


_GL_UNIFORM, _GL_UNIFORM_BLOCK, _GL_PROGRAM_OUTPUT = 0x92E1, 0x92E2, 0x92E4
_GL_ACTIVE_RESOURCES = 0x92F5
_GL_TYPE, _GL_ARRAY_SIZE, _GL_OFFSET, _GL_BLOCK_INDEX = 0x92FA, 0x92FB, 0x92FC, 0x92FD
_GL_ARRAY_STRIDE, _GL_MATRIX_STRIDE, _GL_IS_ROW_MAJOR, _GL_LOCATION = 0x92FE, 0x92FF, 0x9300, 0x930E


class _Introspection:
    """GL 4.3 program-interface queries moderngl does not expose (outputs, block member offsets)."""

    def __init__(self, ctx: moderngl.Context, program: moderngl.Program) -> None:
        self._iface, self._name, self._props = gl_functions(
            ctx, "glGetProgramInterfaceiv", "glGetProgramResourceName", "glGetProgramResourceiv")
        self.glo = program.glo

    def resources(self, interface: int, props: Sequence[int]) -> list[tuple[str, list[int]]]:
        count = ctypes.c_int(0)
        self._iface(self.glo, interface, _GL_ACTIVE_RESOURCES, ctypes.byref(count))
        out = []
        for k in range(count.value):
            buf = ctypes.create_string_buffer(1024)
            self._name(self.glo, interface, k, len(buf), None, buf)
            wanted = (ctypes.c_uint * len(props))(*props)
            values = (ctypes.c_int * len(props))()
            self._props(self.glo, interface, k, len(props), wanted, len(props), None, values)
            out.append((buf.value.decode("utf-8", "replace"), list(values)))
        return out

    def outputs(self) -> dict[str, tuple[str, int]]:
        return {n: (glsl_type_name(t), loc) for n, (t, loc)
                in self.resources(_GL_PROGRAM_OUTPUT, [_GL_TYPE, _GL_LOCATION]) if not n.startswith("gl_")}

    def block_members(self, block_index: int) -> dict[str, tuple[str, int, int, int, int, int]]:
        """name -> (type, array size, offset, array stride, matrix stride, row major) of a block's members."""
        out = {}
        for n, (t, size, offset, block, astride, mstride, row_major) in self.resources(
                _GL_UNIFORM, [_GL_TYPE, _GL_ARRAY_SIZE, _GL_OFFSET, _GL_BLOCK_INDEX, _GL_ARRAY_STRIDE,
                              _GL_MATRIX_STRIDE, _GL_IS_ROW_MAJOR]):
            if block == block_index:
                out[n] = (glsl_type_name(t), size, offset, astride, mstride, row_major)
        return out


def _indent(text: str) -> str:
    return text.replace("\n", "\n      ")


def _strip_comments(text: str) -> str:
    return re.sub(r"//[^\n]*|/\*.*?(?:\*/|\Z)", " ", text, flags=re.S)


def _declares(source: str | None, kind: str, name: str) -> bool:
    """Whether GLSL `source` declares an input/output/uniform block `name` (it may be unused)."""
    if source is None:
        return False
    text = _strip_comments(source)
    n = re.escape(name)
    pattern = {"in": rf"\bin\b[^;{{}}]*\b{n}\s*;", "out": rf"\bout\b[^;{{}}]*\b{n}\s*(?:\[[^\]]*\])?\s*;",
               "block": rf"\buniform\s+{n}\s*\{{"}[kind]
    return re.search(pattern, text) is not None


@dataclass
class _UniformPlan:
    member: moderngl.Uniform
    glsl_type: str
    elements: list[tuple[Quantity, int | None]]
    scope: str


class _Analysis:
    """Matches a program against a profile: `problems`, and what to write where."""

    def __init__(self, profile: Profile, ctx: moderngl.Context, program: moderngl.Program,
                 vertex_source: str | None, fragment_source: str | None) -> None:
        self.profile = profile
        self.problems: list[str] = []
        self.notes: list[str] = []  # accepted, but worth telling the student
        self.uniforms: list[_UniformPlan] = []
        self.blocks: list[tuple[BlockSpec, moderngl.UniformBlock]] = []
        self.rebind: list[tuple[moderngl.UniformBlock, int]] = []
        members = {name: program[name] for name in program}
        intro = _Introspection(ctx, program)
        self._attributes(members, vertex_source)
        self._output(intro, fragment_source)
        self._blocks(members, intro, vertex_source, fragment_source)
        self._uniforms(members)

    def _attributes(self, members: dict, vertex_source: str | None) -> None:
        p = self.profile
        active = {n: m for n, m in members.items() if isinstance(m, moderngl.Attribute) and not n.startswith("gl_")}
        known = {a.name for a in p.attributes.values()}
        unknown = sorted(set(active) - known)
        feeds = ", ".join(f"{a.name} ({'|'.join(a.types)}"
                          + ("" if a.location is None else f", location {a.location}") + ")"
                          for a in p.attributes.values())
        for name in unknown:
            self.problems.append(f"vertex input '{name}' ({glsl_type_name(active[name].gl_type)}) is not one "
                                 f"profile '{p.name}' feeds; it feeds {feeds}")
        for spec in p.attributes.values():
            attr = active.get(spec.name)
            if attr is None:
                declared = _declares(vertex_source, "in", spec.name)
                if not declared and (vertex_source is not None or unknown or spec.role == "position"):
                    self.problems.append(f"the vertex shader has no input '{spec.name}' (the {spec.role}): "
                                         f"profile '{p.name}' expects `{spec.decl()}`")
                continue
            t = glsl_type_name(attr.gl_type)
            if t not in spec.types:
                self.problems.append(f"vertex input '{spec.name}' is {t}; profile '{p.name}' feeds the "
                                     f"{spec.role} as {' or '.join(spec.types)}: `{spec.decl()}`")
            if spec.location is not None and attr.location != spec.location:
                self.problems.append(f"vertex input '{spec.name}' is at location {attr.location}; profile "
                                     f"'{p.name}' puts it at location {spec.location}: `{spec.decl()}`")

    def _output(self, intro: _Introspection, fragment_source: str | None) -> None:
        spec = self.profile.output
        outputs = intro.outputs()
        found = outputs.get(spec.name)
        if found is None and len(outputs) == 1 and next(iter(outputs.values()))[1] == 0 \
                and spec.location in (None, 0):
            (name, found), = outputs.items()  # the framework binds the only output by location, not by name
            self.notes.append(f"the fragment output is named '{name}', not '{spec.name}' as profile "
                              f"'{self.profile.name}' names it; accepted: its only output at location 0 is the "
                              f"colour whatever its name")
            spec = OutputSpec(name, spec.location)
        if found is None:
            if not _declares(fragment_source, "out", spec.name):
                others = ", ".join(f"'{n}'" for n in outputs) or "none"
                self.problems.append(f"the fragment shader has no output '{spec.name}' (outputs found: {others}): "
                                     f"profile '{self.profile.name}' expects `{spec.decl()}`")
            return
        if spec.location is not None and found[1] != spec.location:
            self.problems.append(f"fragment output '{spec.name}' is at location {found[1]}; profile "
                                 f"'{self.profile.name}' expects `{spec.decl()}`")
        if found[0] not in ("vec4", "vec3"):
            self.problems.append(f"fragment output '{spec.name}' is {found[0]}; the colour is a vec4 (or vec3)")

    def _blocks(self, members: dict, intro: _Introspection, vs: str | None, fs: str | None) -> None:
        p = self.profile
        active = {n: m for n, m in members.items() if isinstance(m, moderngl.UniformBlock)}
        known = {b.name: b for b in p.blocks}
        offered = ", ".join(f"{b.name} (binding {b.binding})" for b in p.blocks) or "none"
        unknown = sorted(set(active) - set(known))
        for name in unknown:
            self.problems.append(f"uniform block '{name}' is not in profile '{p.name}'; its blocks are {offered}")
        for spec in p.blocks:
            block = active.get(spec.name)
            if block is None:
                declared = _declares(vs, "block", spec.name) or _declares(fs, "block", spec.name)
                if not declared and (vs is not None or fs is not None or unknown):
                    self.problems.append(f"the program has no uniform block '{spec.name}': profile '{p.name}' "
                                         f"expects\n      {_indent(spec.declaration)}")
                continue
            before = len(self.problems)
            self._block_layout(spec, block, intro)
            if block.binding != spec.binding:
                if block.binding == 0:  # no binding qualifier (GLSL < 420): give it the profile's
                    self.rebind.append((block, spec.binding))
                else:
                    self.problems.append(f"uniform block '{spec.name}' uses binding {block.binding}; profile "
                                         f"'{p.name}' binds it to {spec.binding}")
            if len(self.problems) == before:
                self.blocks.append((spec, block))

    def _block_layout(self, spec: BlockSpec, block: moderngl.UniformBlock, intro: _Introspection) -> None:
        where = f"uniform block '{spec.name}'"
        expected = f"profile '{self.profile.name}' declares it (std140) as\n      {_indent(spec.declaration)}"
        if block.size not in (spec.end, spec.size):
            self.problems.append(f"{where} is {block.size} bytes, but the std140 layout of the profile's "
                                 f"block is {spec.size} bytes: {expected}")
            return
        got = {}
        for name, info in intro.block_members(block.index).items():
            got[name.removeprefix(spec.name + ".")] = info
        issues = []
        for bl in spec.leaves:
            leaf = bl.leaf
            info = got.pop(leaf.path, None)
            if info is None:
                issues.append(f"no member '{leaf.path}' ({leaf.type} at offset {leaf.offset})")
                continue
            t, size, offset, astride, mstride, row_major = info
            want_array = leaf.array if leaf.array_stride else 1
            if t != leaf.type or size != want_array:
                issues.append(f"'{leaf.path}' is {t}" + (f"[{size}]" if size > 1 else "")
                              + f", not {leaf.type}" + (f"[{want_array}]" if leaf.array_stride else ""))
            elif offset != leaf.offset or (leaf.array_stride and astride != leaf.array_stride):
                issues.append(f"'{leaf.path}' is at offset {offset}, not {leaf.offset}")
            elif row_major:
                issues.append(f"'{leaf.path}' is row_major; the profile writes column-major matrices")
        issues += [f"unexpected member '{n}'" for n in sorted(got)]
        if issues:
            shown = "; ".join(issues[:4]) + (f"; and {len(issues) - 4} more" if len(issues) > 4 else "")
            self.problems.append(f"{where} is laid out differently from the profile's: {shown}. {expected}")

    def _uniforms(self, members: dict) -> None:
        p = self.profile
        unknown: dict[str, list[str]] = {}  # "u_lights[i].x (vec3)" -> element names; one line per group
        for name, member in members.items():
            if not isinstance(member, moderngl.Uniform) or name.startswith("gl_"):
                continue
            t = glsl_type_name(member.gl_type)
            names = [name] if member.array_length == 1 else [f"{name}[{k}]" for k in range(member.array_length)]
            refs = [p.resolve_uniform(n) for n in names]
            if member.array_length == 1 and refs[0] is None:
                refs = [p.resolve_uniform(f"{name}[0]")]
            shown = name if member.array_length == 1 else f"{name}[{member.array_length}]"
            if any(r is None for r in refs):
                missing = names[[r is None for r in refs].index(True)]
                group = re.sub(r"\[\d+\]", "[i]", missing)
                unknown.setdefault(f"{group}\0{t}", []).append(missing)
                continue
            bad = next((q for q, _ in refs if t not in q.types), None)
            if bad is not None:
                self.problems.append(f"uniform '{shown}' is {t}, but profile '{p.name}' maps it to "
                                     f"'{bad.name}', which is {' or '.join(bad.types)}")
                continue
            scope = "object" if any(q.scope == "object" for q, _ in refs) else "frame"
            self.uniforms.append(_UniformPlan(member, t, refs, scope))
        for key, elements in unknown.items():
            pattern, t = key.split("\0")
            shown = elements[0] if len(elements) == 1 else pattern
            count = "" if len(elements) == 1 else f", {len(elements)} of them"
            close = close_names(shown, [u.display for u in p.uniforms])
            hint = f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
            self.problems.append(f"uniform '{shown}' ({t}{count}) is not in profile '{p.name}'{hint}")
        if unknown:
            self.problems.append(f"profile '{p.name}' offers: {p.offers()}")


# =========================================================================== binding


def _uniform_bytes(glsl_type: str, value) -> bytes:
    kind, cols, rows = std140.BASIC_TYPES[glsl_type]
    arr = np.asarray(value, dtype=np.float64)
    if cols > 1:
        arr = arr.reshape(rows, cols).T  # column-major
    dtype = {"f": np.float32, "i": np.int32, "u": np.uint32, "b": np.int32}[kind]
    return np.ascontiguousarray(arr.ravel(), dtype=dtype).tobytes()


class Binder:
    """Writes a scene's data into one program as its profile says: plain uniforms and std140 blocks.

    Owns one buffer per block, bound to the profile's binding points (again before every object, so other
    programs' bindings in between do no harm). Callable as `Renderer.draw_objects`'s `bind` argument.
    `uniform_values` and `block_values` keep the last value written per GLSL name (and block member path);
    `block_data` the last bytes written per block.
    """

    def __init__(self, profile: Profile, ctx: moderngl.Context, program: moderngl.Program,
                 analysis: _Analysis) -> None:
        self.profile = profile
        self.ctx = ctx
        self.program = program
        self._uniforms = analysis.uniforms
        self.notes = list(analysis.notes)
        self._blocks = analysis.blocks
        for block, binding in analysis.rebind:
            block.binding = binding
        self._buffers = {spec.name: ctx.buffer(reserve=max(spec.size, block.size)) for spec, block in self._blocks}
        self._frame: _Frame | None = None
        self.uniform_values: dict[str, list] = {}
        self.block_values: dict[str, dict[str, list]] = {}
        self.block_data: dict[str, bytes] = {}

    def __enter__(self) -> "Binder":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def release(self) -> None:
        for buf in self._buffers.values():
            buf.release()
        self._buffers.clear()

    def __call__(self, program: moderngl.Program, obj: SceneObject, geometry: ObjectGeometry) -> None:
        if program is not self.program:
            raise GraderError("this binder was made for another program")
        self.bind_object(obj, geometry)

    def bind_scene(self, scene: Scene, size: tuple[int, int] | None = None) -> None:
        """Per-frame data: camera matrices and eye, lights, global ambient, light count."""
        m = scene_matrices(scene, size)
        self._frame = _Frame(scene, m["view"], m["projection"], active_light_count(scene))
        self._write(scope="frame", obj=None)

    def bind_object(self, obj: SceneObject, geometry: ObjectGeometry) -> None:
        """Per-object data: model matrices and material (and rebinds every block buffer)."""
        if self._frame is None:
            raise GraderError("Binder.bind_scene must be called before bind_object")
        self._write(scope="object", obj=_Object(geometry.model, geometry.model_it, obj.material))

    def _value(self, q: Quantity, index: int | None, obj: _Object | None, glsl_type: str):
        return _adapt(q.compute(self._frame, obj, index), glsl_type)

    def _write(self, scope: str, obj: _Object | None) -> None:
        for plan in self._uniforms:
            if plan.scope != scope:
                continue
            values = [self._value(q, i, obj, plan.glsl_type) for q, i in plan.elements]
            plan.member.write(b"".join(_uniform_bytes(plan.glsl_type, v) for v in values))
            self.uniform_values[plan.member.name] = values
        for spec, block in self._blocks:
            if spec.scope == scope:
                record = self.block_values.setdefault(spec.name, {})
                items = []
                for bl in spec.leaves:
                    values = [None if ref is None else self._value(ref[0], ref[1], obj, bl.leaf.type)
                              for ref in bl.quantities]
                    items.append((bl.leaf, values))
                    record[bl.leaf.path] = values
                data = std140.pack(self._buffers[spec.name].size, items)
                self._buffers[spec.name].write(data)
                self.block_data[spec.name] = data
            self._buffers[spec.name].bind_to_uniform_block(spec.binding)


__all__ = ["VOCABULARY", "Quantity", "Profile", "ProfileError", "Binder", "load_profile", "load_profile_file",
           "parse_profile", "profiles_that_bind", "close_names", "CLOSE_NAME_CUTOFF", "builtin_profile_paths",
           "DEFAULT_PROFILE", "PROFILES_DIR"]
