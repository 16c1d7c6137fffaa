"""Interface profile files: the TOML a course writes, validated at the edge, and the `Profile` it describes.

`ProfileFile` (pydantic) checks the file's shape: known keys, types, required entries. `parse_profile` then
checks what the shape cannot say (quantity references, GLSL names, std140 layouts, unique bindings) and
builds the `Profile`. Every problem is a `ProfileError` naming the file and the field, blocks and members
by index and name: `blocks[0] (Lights).members[1] (lamps).quantity`.
"""

from __future__ import annotations

import difflib
import json
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from types import UnionType
from typing import Any, Union, get_args, get_origin

import moderngl
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from grader.core.errors import InputError
from grader.core.resources import builtin_or_file, data_dir
from grader.core.tomlfile import read_toml
from grader.interface import std140
from grader.interface.binder import Binder, ProgramMatch, scene_problems
from grader.interface.vocabulary import (
    MAX_LIGHTS,
    SAMPLER_TYPES,
    UNUSED,
    VOCABULARY,
    Quantity,
    Ref,
    canonical_quantity,
    constant_quantity,
    fill_index,
    parse_ref,
    resolve_ref,
    split_scale,
)
from grader.spec.scene import Scene

PROFILES_DIR = data_dir("profiles")
DEFAULT_PROFILE = "pv227"

_NAME = r"[A-Za-z_]\w*"
_UNIFORM_KEY = re.compile(rf"^{_NAME}(?:\[(?:\d+|\{{i\}})\])?(?:\.{_NAME}(?:\[(?:\d+|\{{i\}})\])?)*$")
ROLES = ("position", "normal", "texcoord")
_ROLE_TYPES = {"position": ("vec3", "vec4"), "normal": ("vec3",), "texcoord": ("vec2",)}
Constant = bool | int | float | list[bool | int | float] | list[list[int | float]]
"""A constant's value in a profile file: a bool, a number, a vector or a matrix (a list of columns)."""


class ProfileError(InputError):
    """A profile file is malformed, or a program does not match its profile. `problems` lists each issue."""

    def __init__(self, message: str, *, problems: Sequence[str] = (), file: str | None = None,
                 field: str | None = None, line: int | None = None) -> None:
        self.problems = list(problems)
        super().__init__(message, file=file, field=field, line=line)


# =========================================================================== the file's shape (pydantic)


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class AttributeEntry(_Table):
    name: str
    location: int | None = Field(default=None, ge=0)
    type: list[str] | None = None  # None: every type the role allows

    @field_validator("type", mode="before")
    @classmethod
    def _one_type(cls, value: object) -> object:
        return [value] if isinstance(value, str) else value


class AttributesTable(_Table):
    position: AttributeEntry
    normal: AttributeEntry
    texcoord: AttributeEntry | None = None  # the mesh's texture coordinates (vec2), for texture lookups


class OutputEntry(_Table):
    name: str
    location: int | None = None


class MemberEntry(_Table):
    type: str
    name: str
    quantity: str | list[str] | None = None  # several: the scene must give them equal values
    value: Constant | None = None            # a constant instead of a quantity


class BlockEntry(_Table):
    name: str
    binding: int = Field(ge=0)
    layout: str = "std140"
    members: list[MemberEntry]


class ProfileFile(_Table):
    """A profile file as written (docs/profiles.md)."""

    name: str | None = None
    description: str = ""
    glsl_version: int | None = None
    attributes: AttributesTable
    output: OutputEntry
    uniforms: dict[str, str | list[str] | dict[str, str | list[str]]] = {}
    constants: dict[str, Constant] = {}
    blocks: list[BlockEntry] = []
    structs: dict[str, list[MemberEntry]] = {}


_KINDS = {"string_type": "a string", "int_type": "an integer", "model_type": "a table", "dict_type": "a table",
          "list_type": "an array"}


_UNION_TAG = re.compile(r"^(str|int|float|bool|list\[.*\]|dict\[.*\])$")
_KINDS_OF_UNION = {"an array": "an array of them"}
_KINDS.update({"bool_type": "a boolean", "float_type": "a number"})


def _unwrap(t: Any) -> Any:
    """`X | None` -> X."""
    if get_origin(t) in (Union, UnionType):
        return next(a for a in get_args(t) if a is not type(None))
    return t


def _table_at(loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The model of the table at `loc` inside a ProfileFile (None if `loc` is not a table)."""
    t: Any = ProfileFile
    for part in loc:
        t = _unwrap(t)
        if isinstance(t, type) and issubclass(t, BaseModel):
            t = t.model_fields[str(part)].annotation
        elif get_origin(t) in (list, dict):
            t = get_args(t)[-1]  # list[X] by index, dict[str, X] by key
        else:
            return None
    t = _unwrap(t)
    return t if isinstance(t, type) and issubclass(t, BaseModel) else None


def field_path(loc: Sequence[str | int], data: object) -> str:
    """`("blocks", 0, "members", 1, "quantity")` -> `blocks[0] (Lights).members[1] (lamps).quantity`: entries of
    arrays are named by their `name` when they have one."""
    out, node = "", data
    for part in loc:
        if isinstance(part, int):
            node = node[part] if isinstance(node, list) and part < len(node) else None
            name = node.get("name") if isinstance(node, dict) else None
            out += f"[{part}]" + (f" ({name})" if isinstance(name, str) and re.fullmatch(_NAME, name) else "")
        else:
            node = node.get(part) if isinstance(node, dict) else None
            out += f".{part}" if out else part
    return out


def _message(error: Any) -> str:
    kind, loc = error["type"], error["loc"]
    if kind == "extra_forbidden":
        key = loc[-1]
        table = _table_at(loc[:-1])
        allowed = list(table.model_fields) if table else []
        close = difflib.get_close_matches(str(key), allowed, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        return f"unknown key '{key}'{hint}; allowed here: {', '.join(allowed)}"
    if kind == "missing":
        return f"missing required key '{loc[-1]}'"
    if kind in _KINDS:
        value = error["input"]
        return f"must be {_KINDS[kind]}, not {type(value).__name__} ({value!r})"
    if kind == "greater_than_equal":
        return f"must be >= {error['ctx']['ge']}"
    return str(error["msg"])


def _shape(data: dict[str, Any], source: str) -> ProfileFile:
    try:
        return ProfileFile.model_validate(data)
    except ValidationError as err:
        # a union (`str | list[str]`, a constant's types) fails once per member, each with its tag in `loc`
        grouped: dict[tuple[str | int, ...], list[Any]] = {}
        for e in err.errors():
            loc = tuple(p for p in e["loc"] if not (isinstance(p, str) and _UNION_TAG.match(p)))
            grouped.setdefault(loc, []).append({**e, "loc": loc})
        problems = []
        for loc, errors in grouped.items():
            kinds = [_KINDS[e["type"]] for e in errors if e["type"] in _KINDS]
            if len(errors) > 1 and len(kinds) == len(errors):
                value = errors[0]["input"]
                kinds = list(dict.fromkeys(_KINDS_OF_UNION.get(k, k) for k in kinds))
                msg = f"must be {' or '.join(kinds)}, not {type(value).__name__} ({value!r})"
            else:
                msg = _message(errors[0])
            problems.append((field_path(loc, data) or "(top level)", msg))
        fld, msg = problems[0]
        more = "" if len(problems) == 1 else "; also " + "; ".join(f"{f}: {m}" for f, m in problems[1:4])
        raise ProfileError(msg + more, file=source, field=fld) from None


# =========================================================================== what a Profile holds


@dataclass(frozen=True)
class AttributeSpec:
    role: str                 # "position" | "normal"
    name: str
    location: int | None      # None: any location
    types: tuple[str, ...]

    def decl(self) -> str:
        """The declaration to write, in the profile's first type (its preferred one, as docs/profiles.md shows)."""
        loc = "" if self.location is None else f"layout(location = {self.location}) "
        return f"{loc}in {self.types[0]} {self.name};"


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
    quantities: tuple[str, ...]  # vocabulary references, `{i}` where the key has it; () for a constant or unused
    regex: re.Pattern = field(repr=False, compare=False)
    constant: Any = None      # a constant's value (`[constants]`), else None
    unused: bool = False      # declared "unused": accepted, nothing written
    by_type: tuple[tuple[str, tuple[str, ...]], ...] = ()  # (GLSL type, references) when the mapping is per type

    @property
    def quantity(self) -> str:
        """The first (written) reference, or what the entry is: "unused", "constant ..."."""
        if self.quantities:
            return self.quantities[0]
        return UNUSED if self.unused else constant_quantity(self.constant).name

    def match(self, glsl_name: str, glsl_type: str | None = None) -> tuple[Ref, ...] | None:
        """What `glsl_name` (declared as `glsl_type`, which picks among per-type mappings) receives if it is this
        entry's (the first Ref is written, the others must have the same value in a scene; () if unused), else
        None."""
        m = self.regex.fullmatch(glsl_name)
        if not m:
            return None
        if self.unused:
            return ()
        if not self.quantities:
            return (Ref(constant_quantity(self.constant)),)
        index = m.group("i") if "i" in m.groupdict() else None
        refs = dict(self.by_type).get(glsl_type or "", self.quantities)
        return tuple(resolve_ref(q if index is None else fill_index(q, index)) for q in refs)

    @property
    def display(self) -> str:
        return self.key.replace("{i}", "i")

    @property
    def types(self) -> tuple[str, ...]:
        """The GLSL types the entry accepts."""
        if self.unused:
            return ("any",)
        if not self.quantities:
            return constant_quantity(self.constant).types
        if self.by_type:
            return tuple(t for t, _ in self.by_type)
        return VOCABULARY[canonical_quantity(self.quantities[0])].types


@dataclass(frozen=True)
class MemberSpec:
    type: str                 # as written, e.g. "PhongLight[8]"
    name: str
    quantity: str | None      # leaf: vocabulary reference; struct: prefix; None: padding / no prefix
    also: tuple[str, ...] = ()  # leaf: further references that must have the same value in a scene
    value: Any = None         # leaf: a constant instead of a quantity

    @property
    def parts(self) -> tuple[str, ...]:
        return () if self.quantity is None or self.quantity == UNUSED else (self.quantity, *self.also)


@dataclass(frozen=True)
class BlockLeaf:
    leaf: std140.Leaf
    quantities: tuple[tuple[Ref, ...] | None, ...]  # one per array element (first written); None: padding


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

    @cached_property  # asked at every bind (per frame and object); the spec never changes
    def scope(self) -> str:
        per_object = any(refs is not None and any(r.quantity.scope == "object" for r in refs)
                         for b in self.leaves for refs in b.quantities)
        return "object" if per_object else "frame"


# =========================================================================== what the shape cannot say


def _err(msg: str, file: str, field_: str | None = None) -> ProfileError:
    return ProfileError(msg, file=file, field=field_)


def _check_ref(text: str, types: Sequence[str] | None, file: str, fld: str, *, indexed: bool
               ) -> tuple[Quantity, str | int | None]:
    try:
        q, index, _scale = parse_ref(text)
    except KeyError as exc:
        raise _err(exc.args[0], file, fld) from None
    if isinstance(index, int) and not 0 <= index < MAX_LIGHTS:
        raise _err(f"light index {index} in '{text}' is out of range 0..{MAX_LIGHTS - 1}", file, fld)
    symbolic = isinstance(index, str)
    if indexed and not symbolic:
        raise _err(f"'{text}' needs the light index '{{i}}' (its name or array has one)", file, fld)
    if not indexed and symbolic:
        raise _err(f"'{text}' uses '{{i}}' but its GLSL name has no '[{{i}}]' (nor an array around it)", file, fld)
    if types is not None:
        bad = [t for t in types if t not in q.types]
        if bad:
            raise _err(f"type {bad[0]} does not fit quantity '{q.name}', which is {' or '.join(q.types)}",
                       file, fld)
    return q, index


def _check_constant(value: Any, types: Sequence[str] | None, file: str, fld: str) -> Quantity:
    try:
        q = constant_quantity(value)
    except ValueError as exc:
        raise _err(str(exc), file, fld) from None
    bad = [t for t in types or () if t not in q.types]
    if bad:
        raise _err(f"type {bad[0]} does not fit the constant {value!r}, which is {' or '.join(q.types)}", file, fld)
    return q


def _refs(value: str | list[str], file: str, fld: str) -> tuple[str, ...]:
    refs = (value,) if isinstance(value, str) else tuple(value)
    if not refs:
        raise _err("must name at least one quantity", file, fld)
    if len(refs) > 1 and UNUSED in refs:
        raise _err(f"'{UNUSED}' stands alone: a name is either unused or receives quantities", file, fld)
    return refs


def _members(entries: list[MemberEntry], file: str, fld: str) -> tuple[MemberSpec, ...]:
    if not entries:
        raise _err("must list at least one member", file, fld)
    out: list[MemberSpec] = []
    seen: set[str] = set()
    for k, m in enumerate(entries):
        mf = f"{fld}[{k}]"
        if not re.fullmatch(_NAME, m.name):
            raise _err(f"'{m.name}' is not a GLSL identifier", file, f"{mf}.name")
        mf = f"{mf} ({m.name})"
        if m.name in seen:
            raise _err(f"member '{m.name}' declared twice", file, f"{mf}.name")
        seen.add(m.name)
        try:
            std140.parse_type(m.type)
        except std140.LayoutError as exc:
            raise _err(str(exc), file, f"{mf}.type") from None
        if m.value is not None and m.quantity is not None:
            raise _err("a member has a quantity or a value, not both", file, f"{mf}.value")
        if m.quantity is None:
            out.append(MemberSpec(m.type, m.name, None, (), m.value))
        else:
            refs = _refs(m.quantity, file, f"{mf}.quantity")
            out.append(MemberSpec(m.type, m.name, refs[0], refs[1:]))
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
            if base in std140.BASIC_TYPES:
                if spec.value is not None:
                    _check_constant(spec.value, [base], file, f"{mf}.value")
                for part in spec.parts:  # none: padding, written as zeros
                    scale, rest = split_scale(part)
                    full = f"{prefix}.{rest}" if prefix else rest
                    sign = "" if scale == 1.0 else "-" if scale == -1.0 else f"{scale:g} * "
                    _check_ref(sign + full, [base], file, f"{mf}.quantity", indexed=inner_indexed)
            else:
                if spec.also or spec.value is not None:
                    raise _err("a struct member's quantity is one prefix (its members name the rest)", file,
                               f"{mf}.quantity")
                part = spec.quantity or ""
                full = f"{prefix}.{part}" if prefix and part else prefix or part
                if full and not re.fullmatch(r"light\[\s*(\{i\}|\d+)\s*([+-]\s*\d+\s*)?\]|material", full):
                    raise _err(f"'{full}' is not a struct prefix: a struct member's quantity is 'light[{{i}}]', "
                               f"'light[N]' or 'material' (its members name the rest), or left out",
                               file, f"{mf}.quantity")
                check(structs[base], full, inner_indexed, f"structs.{base}", depth + 1)

    check(members, "", False, f"{fld}.members", 0)

    def quantity_of(path: tuple[tuple[str, int | None], ...]) -> list[tuple[Ref, ...] | None]:
        specs, prefix = members, ""
        for member_name, index in path:
            spec = next(s for s in specs if s.name == member_name)
            base, n = std140.parse_type(spec.type)
            if index is not None:
                prefix = fill_index(prefix, index)
            if base not in std140.BASIC_TYPES:
                part = spec.quantity or ""
                if index is not None:
                    part = fill_index(part, index)
                prefix = f"{prefix}.{part}" if prefix and part else prefix or part
                specs = structs[base]
                continue
            if spec.value is not None:
                return [(Ref(constant_quantity(spec.value)),)] * (n or 1)
            if not spec.parts:
                return [None] * (n or 1)

            def refs(k: int | None, spec: MemberSpec = spec, prefix: str = prefix) -> tuple[Ref, ...]:
                out = []
                for part in spec.parts:
                    scale, rest = split_scale(part)
                    text = f"{prefix}.{rest}" if prefix else rest
                    ref = resolve_ref(text if k is None else fill_index(text, k))
                    out.append(Ref(ref.quantity, ref.index, scale))
                return tuple(out)

            return [refs(None)] if n is None else [refs(k) for k in range(n)]
        raise AssertionError(f"no leaf at {path}")

    leaves = [BlockLeaf(leaf, tuple(quantity_of(leaf.field_path))) for leaf in std140.leaves(fields)]
    return fields, end, leaves


@dataclass(frozen=True)
class Profile:
    """A validated profile: the inputs it feeds, the output it reads, its uniforms and blocks (see the module
    docstring of grader.interface.profiles for how it is used)."""

    name: str
    description: str
    glsl_version: int | None
    path: Path | None
    attributes: dict[str, AttributeSpec]
    output: OutputSpec
    uniforms: tuple[UniformSpec, ...]
    blocks: tuple[BlockSpec, ...]
    structs: dict[str, tuple[MemberSpec, ...]]
    raw: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)  # the parsed file, for pickling

    def __reduce__(self) -> tuple[Callable[..., Profile], tuple[dict[str, Any], str, Path | None]]:
        """Pickled as its file's data (quantities hold functions), re-validated on load: sandbox workers get it."""
        return _unpickle_profile, (self.raw, self.name, self.path)

    @property
    def attribute_names(self) -> tuple[str, ...]:
        """(position input name, normal input name[, texture-coordinate input name]), as
        `Renderer.draw_objects(attributes=...)` wants."""
        names = [self.attributes["position"].name, self.attributes["normal"].name]
        if "texcoord" in self.attributes:
            names.append(self.attributes["texcoord"].name)
        return tuple(names)

    @property
    def output_name(self) -> str:
        return self.output.name

    def resolve(self, glsl_name: str, glsl_type: str | None = None) -> tuple[Ref, ...] | None:
        """What a GLSL uniform name (of `glsl_type`, for per-type mappings) receives: its Refs (the first is
        written; the others must have the same value in a scene), () if the profile declares it unused, None if
        the profile lacks it."""
        for spec in sorted(self.uniforms, key=lambda s: "{i}" in s.key):  # exact names first
            refs = spec.match(glsl_name, glsl_type)
            if refs is not None:
                return refs
        return None

    def resolve_uniform(self, glsl_name: str) -> tuple[Quantity, int | None] | None:
        """The (first) quantity and light index behind a GLSL uniform name, or None if the profile lacks it (or
        declares it unused)."""
        refs = self.resolve(glsl_name)
        return (refs[0].quantity, refs[0].index) if refs else None

    def offers(self) -> str:
        """A one-line summary of the names the profile gives a program (for error messages)."""
        parts = [f"{u.display} ({'|'.join(u.types)})" for u in self.uniforms]
        blocks = [f"block {b.name} (binding {b.binding})" for b in self.blocks]
        return ", ".join(parts + blocks) or "nothing"

    def scene_problems(self, scene: Scene) -> list[str]:
        """Where `scene` gives different values to the quantities one name of this profile receives (an
        instructor's error: the scene does not fit the profile); empty if it fits."""
        return scene_problems(self, scene)

    def check_scenes(self, scenes: Sequence[Scene]) -> None:
        """Raise ProfileError listing every scene that does not fit this profile (see scene_problems)."""
        problems = [p for scene in scenes for p in self.scene_problems(scene)]
        if problems:
            raise ProfileError(f"the assignment's scenes do not fit profile '{self.name}':\n"
                               + "\n".join(f"  - {p}" for p in problems), problems=problems,
                               file=str(self.path or self.name))

    def check(self, ctx: moderngl.Context, program: moderngl.Program, *, vertex_source: str | None = None,
              fragment_source: str | None = None) -> list[str]:
        """Every way `program` does not match this profile (empty if it matches)."""
        return ProgramMatch(self, ctx, program, vertex_source, fragment_source).problems

    def binder(self, ctx: moderngl.Context, program: moderngl.Program, *, vertex_source: str | None = None,
               fragment_source: str | None = None) -> Binder:
        """A binder for `program`; raises ProfileError naming every mismatch with the profile."""
        analysis = ProgramMatch(self, ctx, program, vertex_source, fragment_source)
        if analysis.problems:
            raise ProfileError(
                f"the program compiles but does not match the course's interface (profile '{self.name}'):\n"
                + "\n".join(f"  - {p}" for p in analysis.problems), problems=analysis.problems)
        return Binder(self, ctx, program, analysis)

    def notes(self, ctx: moderngl.Context, program: moderngl.Program, *, vertex_source: str | None = None,
              fragment_source: str | None = None) -> list[str]:
        """What the profile accepts from `program` but a student should know (a renamed fragment output)."""
        return ProgramMatch(self, ctx, program, vertex_source, fragment_source).notes


def parse_profile(data: dict[str, Any], *, source: str = "<profile>", default_name: str = "profile") -> Profile:
    """Validate a parsed profile file; every problem is a ProfileError naming `source` and the field."""
    f = source
    file = _shape(data, f)
    attributes = {}
    for role in ROLES:
        entry: AttributeEntry | None = getattr(file.attributes, role)
        if entry is None:
            continue  # texcoord is optional
        a = entry
        types = a.type if a.type is not None else list(_ROLE_TYPES[role])
        for t in types:
            if t not in _ROLE_TYPES[role]:
                raise _err(f"the {role} input can be {' or '.join(_ROLE_TYPES[role])}, not {t!r}", f,
                           f"attributes.{role}.type")
        attributes[role] = AttributeSpec(role, a.name, a.location, tuple(types))
    if len({a.name for a in attributes.values()}) < len(attributes):
        raise _err("position, normal and texcoord inputs need different names", f, "attributes")
    output = OutputSpec(file.output.name, file.output.location)

    uniforms = []
    uniform_entries: list[tuple[str, str | list[str] | dict[str, str | list[str]] | None, Any]] = [
        (k, v, None) for k, v in file.uniforms.items()]
    uniform_entries += [(k, None, v) for k, v in file.constants.items()]
    for key, value, constant in uniform_entries:
        fld = f"uniforms.{key}" if constant is None else f"constants.{key}"
        if not _UNIFORM_KEY.match(key) or key.count("{i}") > 1:
            raise _err(f"'{key}' is not a GLSL uniform name (identifiers, '.', and [N] or one [{{i}}])", f, fld)
        if key in file.uniforms and key in file.constants:
            raise _err(f"'{key}' is both in [uniforms] and in [constants]", f, fld)
        regex = re.compile(re.escape(key).replace(re.escape("{i}"), r"(?P<i>\d+)"))
        if value is None:
            _check_constant(constant, None, f, fld)
            uniforms.append(UniformSpec(key, (), regex, constant=constant))
            continue
        if isinstance(value, dict):  # per GLSL type: { vec3 = "material.diffuse", sampler2D = "..." }
            if not value:
                raise _err("must map at least one GLSL type", f, fld)
            alternatives = []
            for glsl_type, sub in value.items():
                tf = f"{fld}.{glsl_type}"
                if glsl_type not in std140.BASIC_TYPES and glsl_type not in SAMPLER_TYPES:
                    raise _err(f"'{glsl_type}' is not a GLSL type (a per-type mapping's keys are types)", f, tf)
                sub_refs = _refs(sub, f, tf)
                for k, ref in enumerate(sub_refs):
                    _check_ref(ref, [glsl_type], f, tf if len(sub_refs) == 1 else f"{tf}[{k}]", indexed="{i}" in key)
                alternatives.append((glsl_type, sub_refs))
            uniforms.append(UniformSpec(key, alternatives[0][1], regex, by_type=tuple(alternatives)))
            continue
        refs = _refs(value, f, fld)
        if refs == (UNUSED,):
            uniforms.append(UniformSpec(key, (), regex, unused=True))
            continue
        common: set[str] | None = None
        for k, ref in enumerate(refs):
            q, _ = _check_ref(ref, None, f, fld if len(refs) == 1 else f"{fld}[{k}]", indexed="{i}" in key)
            common = set(q.types) if common is None else common & set(q.types)
        if not common:
            raise _err(f"{' and '.join(repr(r) for r in refs)} have no GLSL type in common: one uniform cannot "
                       f"receive them all", f, fld)
        uniforms.append(UniformSpec(key, refs, regex))

    structs: dict[str, tuple[MemberSpec, ...]] = {}
    for sname, entries in file.structs.items():
        if not re.fullmatch(_NAME, sname) or sname in std140.BASIC_TYPES:
            raise _err(f"'{sname}' is not a valid struct name", f, f"structs.{sname}")
        structs[sname] = _members(entries, f, f"structs.{sname}")

    blocks = []
    bindings: dict[int, str] = {}
    for k, b in enumerate(file.blocks):
        if not re.fullmatch(_NAME, b.name):
            raise _err(f"'{b.name}' is not a GLSL identifier", f, f"blocks[{k}].name")
        fld = f"blocks[{k}] ({b.name})"
        if b.binding in bindings:
            raise _err(f"binding {b.binding} is already used by block {bindings[b.binding]}", f, f"{fld}.binding")
        bindings[b.binding] = b.name
        if b.layout != "std140":
            raise _err(f"layout must be \"std140\", not {b.layout!r}", f, f"{fld}.layout")
        members = _members(b.members, f, f"{fld}.members")
        fields, end, leaves = _resolve_block(members, structs, f, fld)
        pairs = {s: [(m.type, m.name) for m in ms] for s, ms in structs.items()}
        blocks.append(BlockSpec(b.name, b.binding, members, tuple(fields), end, tuple(leaves),
                                std140.declaration(b.name, fields, binding=b.binding, structs=pairs)))
    if len({b.name for b in blocks}) != len(blocks):
        raise _err("two blocks share a name", f, "blocks")
    return Profile(file.name if file.name is not None else default_name, file.description, file.glsl_version,
                   None, attributes, output, tuple(uniforms), tuple(blocks), structs, data)


def _unpickle_profile(raw: dict[str, Any], name: str, path: Path | None) -> Profile:
    """The profile of that file data, parsed once per process (a sandbox worker receives one with every job;
    parsing it takes longer than drawing a small scene). Profiles are immutable, so one object serves all."""
    key = (json.dumps(raw, sort_keys=True, default=str), name, str(path))
    found = _UNPICKLED.get(key)
    if found is None:
        if len(_UNPICKLED) >= 32:
            _UNPICKLED.pop(next(iter(_UNPICKLED)))
        found = _UNPICKLED[key] = replace(parse_profile(raw, source=str(path or name), default_name=name), path=path)
    return found


_UNPICKLED: dict[tuple[str, str, str], Profile] = {}


def load_profile_file(path: str | Path) -> Profile:
    """The profile in a TOML file (named by its stem unless it says `name`)."""
    path = Path(path)
    data = read_toml(path, ProfileError, "profile")
    return replace(parse_profile(data, source=str(path), default_name=path.stem), path=path)


def builtin_profile_paths() -> dict[str, Path]:
    """Built-in profiles by name: `profiles/NAME.toml`, and `profiles/examples/NAME.toml` as `examples/NAME`."""
    out = {p.stem: p for p in sorted(PROFILES_DIR.glob("*.toml"))}
    out.update({f"examples/{p.stem}": p for p in sorted((PROFILES_DIR / "examples").glob("*.toml"))})
    return out


def load_profile(name_or_path: str | Path = DEFAULT_PROFILE) -> Profile:
    """A built-in profile by name (`pv227`, `uniforms`, `examples/cookbook`, ...), else a profile file."""
    return load_profile_file(builtin_or_file(name_or_path, builtin_profile_paths(), "profile", ProfileError))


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
