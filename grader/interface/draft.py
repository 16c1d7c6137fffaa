"""A profile drafted from a working program: `grader profile draft`.

`draft_profile(ctx, program, ...)` introspects what a linked program keeps active (vertex inputs, fragment
outputs, plain uniforms, std140 blocks) and maps every name to its most likely quantity by its name and GLSL
type: `aPos` is the position, `NormalMatrix` `normal_matrix_eye`, `pointLights[0].linear`
`light[{i}+1].attenuation_linear` when a `dirLight` comes first, `material.diffuse` as a sampler LearnOpenGL's
`material.diffuse_colour_map`. Where a guess could be wrong (a direction towards the light or of travel, world
or eye space, a cutoff's unit, a colour that feeds several terms, a constant) the line says
`# unsure: ...`; a name with no likely quantity becomes `"unused"`, unsure. The result is TOML text
(`Draft.text`): a course edits the unsure lines and has its profile.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from dataclasses import dataclass, field

import moderngl

from grader.interface.introspect import ProgramInterface, member_type, strip_comments

_ROLE_WORDS = {"position": ("position", "pos", "vertex", "vert", "p"), "normal": ("normal", "norm", "nor", "n"),
               "texcoord": ("texcoord", "texcoords", "uv", "tex", "st", "coord")}


def _toml(value: object) -> str:
    """A TOML value (strings and lists as JSON, which TOML reads alike; booleans lower case)."""
    return str(value).lower() if isinstance(value, bool) else json.dumps(value)


def _key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z_]\w*", key) else json.dumps(key)


def _flat(text: str) -> str:
    """`u_LightPosition` -> "lightposition": lower case, no underscores or common prefixes."""
    t = re.sub(r"^(u|a|v|in|i|vs|fs)_", "", text)
    t = re.sub(r"^(u|a|in)(?=[A-Z])", "", t)
    return t.replace("_", "").lower()


@dataclass
class Entry:
    """One line of the drafted profile: `key = value`, with why it is unsure (None: sure)."""

    key: str
    value: object
    unsure: str | None = None

    def line(self) -> str:
        text = f"{_key(self.key)} = {_toml(self.value)}"
        return text + (f"  # unsure: {self.unsure}" if self.unsure else "")


@dataclass
class Draft:
    name: str
    glsl_version: int | None
    attributes: dict[str, tuple[str, int, str]] = field(default_factory=dict)  # role -> (name, location, type)
    attribute_notes: list[str] = field(default_factory=list)
    output: tuple[str, int] | None = None
    uniforms: list[Entry] = field(default_factory=list)
    constants: list[Entry] = field(default_factory=list)
    blocks: list[str] = field(default_factory=list)    # TOML text of [[blocks]] and [structs]
    source: str = ""

    @property
    def unsure(self) -> int:
        return sum(1 for e in self.uniforms + self.constants if e.unsure) + len(self.attribute_notes) \
            + sum(text.count("# unsure") for text in self.blocks)

    @property
    def text(self) -> str:
        out = [f"# Drafted by `grader profile draft` from {self.source}. Check every line marked \"unsure\" (and",
               "# the space: world or eye), then grade a correct submission with it (docs/profiles.md).",
               f"name = {json.dumps(self.name)}",
               f"description = {json.dumps('drafted from ' + self.source)}"]
        if self.glsl_version:
            out.append(f"glsl_version = {self.glsl_version}")
        out += ["", "[attributes]"]
        for role, (name, location, glsl_type) in self.attributes.items():
            out.append(f"{role} = {{ name = {_toml(name)}, location = {location}, type = {_toml(glsl_type)} }}")
        out += [f"# unsure: {note}" for note in self.attribute_notes]
        out += ["", "[output]"]
        if self.output:
            out += [f"name = {json.dumps(self.output[0])}", f"location = {self.output[1]}"]
        else:
            out += ['name = "FragColor"  # unsure: the program has no fragment output']
        if self.uniforms:
            out += ["", "[uniforms]"] + [e.line() for e in self.uniforms]
        if self.constants:
            out += ["", "[constants]"] + [e.line() for e in self.constants]
        for text in self.blocks:
            out += ["", text]
        return "\n".join(out) + "\n"


# =========================================================================== guessing one name


@dataclass
class _Context:
    space: str                              # "world" or "eye"
    space_sure: bool
    light_base: dict[str, int]              # light owner (flat) -> index of its first light
    light_arrays: set[str]                  # owners that are arrays (indexed by {i})
    spot_owners: set[str]                   # owners with a cutoff member
    smooth_owners: set[str] = field(default_factory=set)  # owners with an outer (and inner) cutoff
    sources: str = ""                       # the shaders' text, comments removed (for hints such as `-dir`)

    def negated(self, glsl_name: str) -> bool | None:
        """Whether the sources use `glsl_name` negated (`-light.direction`); None without sources."""
        if not self.sources:
            return None
        parts = re.sub(r"\[\d+\]", "", glsl_name).split(".")
        member = re.escape(parts[-1])
        # `-light.direction` also where a function's parameter holds the struct (`CalcDirLight(DirLight light)`)
        owner = r"[A-Za-z_]\w*(?:\[[^\]]*\])?\." if len(parts) > 1 else ""
        return re.search(rf"-\s*{owner}{member}\b", self.sources) is not None


def _light_owner(parts: list[str]) -> str | None:
    """The light a name belongs to: the flat name of its first part if that names a light, else None."""
    first = _flat(re.sub(r"\[.*", "", parts[0]))
    if re.search(r"light|lamp|sun|spot", first):
        return first
    return None


def _light_ref(owner: str, ctx: _Context, member: str) -> str:
    base = ctx.light_base.get(owner, 0)
    if owner in ctx.light_arrays:
        index = "{i}" if base == 0 else f"{{i}}+{base}"
    else:
        index = str(base)
    return f"light[{index}].{member}"


def _guess_light(owner: str, member: str, glsl_type: str, ctx: _Context, glsl_name: str = ""
                 ) -> tuple[object, str | None] | None:
    """(quantity reference(s), unsure reason) of a light member, or None."""
    s = ctx.space
    space_note = None if ctx.space_sure else f"{s} space? (the program's matrices do not say)"
    spot = owner in ctx.spot_owners or "spot" in owner

    def ref(q: str) -> str:
        return _light_ref(owner, ctx, q)

    member = re.sub(r"^atten(uation)?(?=constant|linear|quadratic)", "", member)

    if re.fullmatch(r"(light)?(position|pos)", member) and glsl_type in ("vec3", "vec4"):
        return ref(f"position_{s}"), space_note
    if re.fullmatch(r"(light)?(direction|dir)", member) and glsl_type == "vec3":
        if spot:
            return ref(f"spot_direction_{s}"), space_note
        if ctx.negated(glsl_name) is False:  # used as it is: towards the light (lighthouse3d's l_dir)
            return ref(f"direction_{s}"), ("towards the light (the shader uses it as it is); a direction of "
                                           "travel: '-" + ref(f"direction_{s}") + "'")
        return "-" + ref(f"direction_{s}"), ("a direction of travel (the shader negates it: LearnOpenGL's "
                                              "dirLight.direction); towards the light: drop the '-'")
    if re.fullmatch(r"spot(direction|dir)", member):
        return ref(f"spot_direction_{s}"), space_note
    colours: tuple[tuple[tuple[str, ...], str], ...] = (
        (("ambient", "la", "ia", "ambientcolor", "ambientcolour"), "ambient"),
        (("diffuse", "ld", "id", "diffusecolor", "diffusecolour"), "diffuse"),
        (("specular", "ls", "is", "specularcolor", "specularcolour"), "specular"))
    for names, q in colours:
        if member in names or member == "light" + names[0]:
            return ref(q), None
    if member in ("color", "colour", "intensity", "l", "lightcolor", "lightcolour", "lightintensity", "i"):
        return [ref("diffuse"), ref("specular")], ("one colour for diffuse and specular (the scenes must give them "
                                                   "equal values); also the ambient? add it to the list")
    attenuation: tuple[tuple[tuple[str, ...], str], ...] = (
        (("constant", "kc", "constantattenuation"), "attenuation_constant"),
        (("linear", "kl", "linearattenuation"), "attenuation_linear"),
        (("quadratic", "kq", "quadraticattenuation"), "attenuation_quadratic"),
        (("attenuation", "atten"), "attenuation"))
    for names, q in attenuation:
        if member in names:
            return ref(q), None
    if "cutoff" in member or member in ("cosangle", "angle") or re.search(r"inner|outer", member):
        smooth = "a smooth spot edge (conventions.spot_edge = \"smooth\"): the cosines of"
        if "outer" in member:
            return ref("spot_cos_cutoff"), f"{smooth} the outer cone (spot_cutoff_deg)"
        if "inner" in member and "cos" in member:
            return ref("spot_cos_inner"), None
        if "inner" in member or owner in ctx.smooth_owners:
            return ref("spot_cos_inner"), f"{smooth} the inner cone (spot_inner_deg)"
        if "cos" in member:
            return ref("spot_cos_cutoff"), None
        return ref("spot_cos_cutoff"), ("the cosine of the half-angle? degrees: spot_cutoff_deg; radians: "
                                        "0.0174533 * spot_cutoff_deg")
    if member in ("exponent", "spotexponent", "falloff"):
        return ref("spot_exponent"), None
    return None


def _guess(name: str, glsl_type: str, ctx: _Context, matrices: dict[str, str]
           ) -> tuple[str, object, str | None]:
    """("uniform"|"constant", value, unsure reason) for one active uniform name (`{i}` already in it)."""
    parts = name.split(".")
    member = _flat(re.sub(r"\[.*", "", parts[-1]))
    whole = _flat(re.sub(r"\[[^\]]*\]", "", name).replace(".", ""))
    owner = _light_owner(parts) if len(parts) > 1 else None
    if re.match(r"l_", parts[-1]):  # lighthouse3d: l_dir, l_pos, l_spotDir
        guessed = _guess_light("light", _flat(parts[-1][2:]), glsl_type, ctx, name)
        if guessed:
            return "uniform", *guessed
    if len(parts) == 1 and re.match(r"(light|lamp|sun)", member):
        owner = re.match(r"(light|lamp|sun)", member).group(1)  # type: ignore[union-attr]
        guessed = _guess_light(owner, member, glsl_type, ctx, name) or _guess_light(
            owner, member.removeprefix(owner), glsl_type, ctx, name)
        if guessed:
            return "uniform", *guessed
    if owner is not None:
        if glsl_type in ("int", "uint") and re.search(r"count|num|number|nr", member):
            return "uniform", "light_count", None
        if glsl_type == "bool":
            return "constant", True, "a switch: true (lights past the scene's are dark anyway)"
        guessed = _guess_light(owner, member, glsl_type, ctx, name)
        if guessed:
            return "uniform", *guessed
    if glsl_type in ("mat4", "mat3"):
        if name.split(".")[-1] in matrices:
            return "uniform", matrices[name.split(".")[-1]], None
        if name in matrices:
            return "uniform", matrices[name], None if not matrices[name].endswith("?") else "which matrix?"
    material = len(parts) > 1 and re.search(r"material|mat$|^m$", _flat(parts[0]))
    if material or member in ("ka", "kd", "ks", "shininess", "shine", "specularexponent"):
        is_sampler = glsl_type.startswith("sampler")
        for names, kind in ((("ambient", "ka"), "ambient"), (("diffuse", "kd", "color", "colour", "albedo"),
                                                            "diffuse"), (("specular", "ks"), "specular")):
            if member in names:
                if is_sampler:
                    return "uniform", f"material.{kind}_colour_map", (
                        f"the map holds the {kind} colour (LearnOpenGL); a map the shader multiplies by a colour: "
                        f"material.{kind}_map" + ("; used for the ambient term too? add "
                                                  "'material.ambient_colour_map'" if kind == "diffuse" else ""))
                return "uniform", f"material.{kind}", None
        if member in ("shininess", "shine", "exponent", "specularexponent", "power", "ns"):
            return "uniform", "material.shininess", None
        if member in ("alpha", "opacity", "d"):
            return "uniform", "material.alpha", None
    if glsl_type.startswith("sampler"):
        kind = "specular" if "spec" in member else "ambient" if "ambient" in member else "diffuse"
        return "uniform", f"material.{kind}_map", f"which map? ({kind} guessed from the name)"
    if whole in ("viewpos", "eyepos", "camerapos", "campos", "eyeposition", "viewposition", "cameraposition",
                 "eye", "eyeworld", "viewerpos", "eyepositionworld"):
        return "uniform", "eye_position_world", None
    if member in ("objectcolor", "objectcolour", "color", "colour", "albedo"):
        return "uniform", ["material.diffuse", "material.ambient"], (
            "the object's colour for ambient and diffuse (the scenes must give them equal values)")
    if re.fullmatch(r"(global|scene|world)?ambient(color|colour|light)?", member) and glsl_type in ("vec3", "vec4"):
        return "uniform", "global_ambient", None if re.match(r"global|scene", member) else "the global ambient colour?"
    if glsl_type == "bool":
        return "constant", True, "a switch: true or false?" + (" (true: Blinn-Phong)" if "blinn" in member else "")
    if glsl_type == "float" and "strength" in member:
        value = 0.1 if "ambient" in member else 0.5 if "spec" in member else 1.0
        return "constant", value, ("a constant: the value the course uses (write scenes that agree with it, e.g. "
                                   "a light ambient of this times its diffuse)")
    if glsl_type in ("int", "uint") and re.search(r"count|num|number|nr", member):
        return "uniform", "light_count", "the number of lights?"
    if glsl_type == "float" and member in ("shininess", "shine"):
        return "uniform", "material.shininess", None
    return "uniform", "unused", f"no quantity found for '{name}' ({glsl_type})"


_MATRIX_WORDS = [
    (r"(modelviewprojection|mvp|pvm|modelviewproj|mvpmatrix|modelviewprojectionmatrix)", "model_view_projection"),
    (r"(modelview|mv|viewmodel|vm|modelviewmatrix|mvmatrix)", "model_view"),
    (r"(viewprojection|viewproj|vp|viewprojectionmatrix)", "view_projection"),
    (r"(model|modelmatrix|world|worldmatrix|m)", "model"),
    (r"(view|viewmatrix|camera|v)", "view"),
    (r"(projection|proj|projectionmatrix|projmatrix|p|persp|perspective)", "projection"),
]


def _matrices(uniforms: dict[str, str]) -> tuple[dict[str, str], str, bool]:
    """Matrix uniforms -> quantities, and the space (world or eye) they suggest, and whether that is sure."""
    out: dict[str, str] = {}
    for name, t in uniforms.items():
        flat = _flat(name)
        inverse = bool(re.search(r"inv|inverse", flat))
        base = re.sub(r"(inverse|inv)", "", flat).removesuffix("matrix") or flat
        base = re.sub(r"^m(?=pvm|mvp|vm|pv|viewmodel|modelview|model|view|proj|normal)", "", base)  # m_pvm
        if t == "mat3":
            if re.search(r"normal", flat) or flat in ("modelit", "nm", "modelinvtranspose", "modelinversetranspose"):
                out[name] = "normal_matrix_?" if "model" not in flat else "normal_matrix_world"
            elif "view" in flat:
                out[name] = "view_inverse_transpose"
            continue
        if t != "mat4":
            continue
        for pattern, q in _MATRIX_WORDS:
            if re.fullmatch(pattern, base) or re.fullmatch(pattern, base + "matrix"):
                out[name] = q + ("_inverse" if inverse else "")
                break
    found = set(out.values())
    if "model_view" in found or "model_view_projection" in found and "model" not in found:
        space, sure = "eye", "model_view" in found
    elif "model" in found:
        space, sure = "world", True
    else:
        space, sure = "eye", False
    for name, q in out.items():
        if q == "normal_matrix_?":
            out[name] = f"normal_matrix_{space}"
    return out, space, sure


def _light_layout(names: Iterable[str]) -> tuple[dict[str, int], set[str], set[str], set[str]]:
    """Light owners in order of first appearance, directional ones first; each owner's first light index, the
    array owners, and the owners with a cutoff (spots)."""
    order: list[str] = []
    sizes: dict[str, int] = {}
    arrays: set[str] = set()
    spots: set[str] = set()
    smooth: set[str] = set()
    for name in names:
        parts = name.split(".")
        owner = _light_owner(parts) if len(parts) > 1 else None
        if owner is None:
            continue
        m = re.match(r"[^\[]*\[(\d+)\]", parts[0])
        if owner not in sizes:
            order.append(owner)
            sizes[owner] = 1
        if m:
            arrays.add(owner)
            sizes[owner] = max(sizes[owner], int(m.group(1)) + 1)
        if "cutoff" in _flat(parts[-1]):
            spots.add(owner)
        if "outer" in _flat(parts[-1]):
            smooth.add(owner)
    order.sort(key=lambda o: 0 if re.search(r"dir|sun", o) else 2 if o in spots and o not in arrays else 1)
    base, k = {}, 0
    for owner in order:
        base[owner] = k
        k += sizes[owner]
    return base, arrays, spots, smooth


# =========================================================================== the program


def _attributes(draft: Draft, active: dict[str, tuple[str, int]]) -> None:
    left = dict(active)
    for role, words in _ROLE_WORDS.items():
        want = {"position": ("vec3", "vec4"), "normal": ("vec3",), "texcoord": ("vec2",)}[role]
        for name, (t, loc) in list(left.items()):
            flat = _flat(name).removeprefix("vertex") or _flat(name)
            if t in want and any(flat == w or flat.startswith(w) or flat.endswith(w) for w in words):
                draft.attributes[role] = (name, loc, t)
                del left[name]
                break
    for role, fallback in (("position", 0), ("normal", 1)):
        if role not in draft.attributes:
            for name, (t, loc) in list(left.items()):
                if loc == fallback:
                    draft.attributes[role] = (name, loc, t)
                    draft.attribute_notes.append(f"'{name}' taken as the {role} (by its location)")
                    del left[name]
                    break
    for name, (t, loc) in left.items():
        draft.attribute_notes.append(f"vertex input '{name}' ({t}, location {loc}) is none of position, normal, "
                                     f"texcoord: profiles feed only these")
    if "position" not in draft.attributes:
        draft.attributes["position"] = ("position", 0, "vec3")
        draft.attribute_notes.append("no position input found")
    if "normal" not in draft.attributes:
        draft.attributes["normal"] = ("normal", 1, "vec3")
        draft.attribute_notes.append("no normal input found (unused ones are dropped by the compiler: name it here)")


def _grouped(names: dict[str, str], arrays: set[str]) -> dict[str, tuple[str, str]]:
    """GLSL uniform names -> profile keys: elements of light arrays as `[{i}]` (one key for all)."""
    out: dict[str, tuple[str, str]] = {}
    for name, t in names.items():
        parts = name.split(".")
        owner = _light_owner(parts) if len(parts) > 1 else None
        if owner in arrays:
            key = re.sub(r"^([^\[]*)\[\d+\]", r"\1[{i}]", name)
        else:
            key = name
        out.setdefault(key, (name, t))
    return out


def _block_text(block_name: str, binding: int, members: dict[str, tuple[str, int, int, int, int, int]],
                ctx: _Context, matrices: dict[str, str]) -> str:
    material_block = "material" in block_name.lower()
    """TOML of a `[[blocks]]` entry (and the `[structs]` its struct members need) rebuilt from GL's members."""
    top: dict[str, list[tuple[str, str, int, int]]] = {}
    for name, (t, size, *_rest) in sorted(members.items(), key=lambda kv: kv[1][2]):
        name = name.removeprefix(block_name + ".")
        m = re.match(r"([A-Za-z_]\w*)(\[(\d+)\])?(\.(.+))?$", name)
        if not m:
            continue
        top.setdefault(m.group(1), []).append((m.group(5) or "", t, int(m.group(3) or 0), size))
    lines, structs = [], []
    for member, items in top.items():
        if all(sub == "" for sub, *_ in items):
            sub, t, _, size = items[0]
            glsl = t + (f"[{size}]" if size > 1 else "")
            kind, value, unsure = _guess(f"material.{member}" if material_block else member, t, ctx, matrices)
            q = "quantity" if kind == "uniform" else "value"
            entry = f'    {{ type = "{glsl}", name = "{member}", {q} = {_toml(value)} }},'
            if value == "unused":
                entry = f'    {{ type = "{glsl}", name = "{member}" }},'
            lines.append(entry + (f"  # unsure: {unsure}" if unsure else ""))
            continue
        count = max(k for _, _, k, _ in items) + 1
        struct = member[:1].upper() + member[1:] + "Struct"
        fields = [(sub, t) for sub, t, k, _ in items if k == 0]
        is_light = re.search(r"light|lamp", member.lower())
        prefix = ("light[{i}]" if count > 1 else "light[0]") if is_light else "material" if "mat" in member.lower() \
            else ""
        struct_lines = []
        for sub, t in fields:
            probe = f"{member}{'[0]' if count > 1 else ''}.{sub}"
            kind, value, unsure = _guess(probe, t, ctx, matrices)
            text = value if isinstance(value, str) else value[0] if isinstance(value, list) else None
            if isinstance(text, str) and prefix and text.startswith(("light[", "material.")):
                text = re.sub(r"^(-?)(light\[[^\]]*\]|material)\.", r"\1", text)
            entry = f'    {{ type = "{t}", name = "{sub}"' + (f", quantity = {json.dumps(text)}" if text and text
                                                                  != "unused" else "") + " },"
            struct_lines.append(entry + (f"  # unsure: {unsure}" if unsure else ""))
        structs.append(f"[structs]\n{struct} = [\n" + "\n".join(struct_lines) + "\n]")
        glsl = struct + (f"[{count}]" if count > 1 else "")
        lines.append(f'    {{ type = "{glsl}", name = "{member}"' + (f', quantity = "{prefix}"' if prefix else "")
                     + " },")
    block = (f"[[blocks]]\nname = \"{block_name}\"\nbinding = {binding}\nlayout = \"std140\"\nmembers = [\n"
             + "\n".join(lines) + "\n]")
    return "\n\n".join(structs + [block])


def draft_profile(ctx: moderngl.Context, program: moderngl.Program, *, name: str = "course", source: str = "",
                  glsl_version: int | None = None, sources: Iterable[str] = ()) -> Draft:
    """The drafted profile of a linked `program` (see the module docstring); `sources`, the shaders' text, give
    hints (a direction the shader negates is a direction of travel)."""
    draft = Draft(name, glsl_version, source=source)
    members = {n: program[n] for n in program}
    draft_attrs = {n: (member_type(m), m.location) for n, m in members.items()
                   if isinstance(m, moderngl.Attribute) and not n.startswith("gl_")}
    _attributes(draft, draft_attrs)
    intro = ProgramInterface(ctx, program)
    outputs = intro.outputs()
    if outputs:
        out_name, (_, loc) = min(outputs.items(), key=lambda kv: kv[1][1])
        draft.output = (out_name, loc)
    uniforms: dict[str, str] = {}
    for n, m in members.items():
        if isinstance(m, moderngl.Uniform) and not n.startswith("gl_"):
            t = member_type(m)
            if m.array_length > 1:
                n = f"{n}[{{i}}]" if re.search(r"light|lamp", n.lower()) else f"{n}[0]"
            uniforms[n] = t
    block_basics = {n.split(".")[-1]: t for b, blk in members.items() if isinstance(blk, moderngl.UniformBlock)
                    for n, (t, *_rest) in intro.block_members(blk.index).items() if "[" not in n}
    matrices, space, sure = _matrices({**block_basics, **uniforms})
    base, arrays, spots, smooth = _light_layout(list(uniforms) + [
        f"{b}.{m}" for b, blk in members.items() if isinstance(blk, moderngl.UniformBlock)
        for m in intro.block_members(blk.index)])
    ctx_ = _Context(space, sure, base, arrays, spots, smooth, strip_comments("\n".join(sources)))
    for key, (glsl_name, t) in _grouped(uniforms, arrays).items():
        if "{i}" in key and "." not in key:  # an array of plain values: lightPos[{i}]
            stem = key.split("[")[0]
            light = re.match(r"(light|lamp|sun)", _flat(stem))
            if light:
                ctx_.light_arrays.add(light.group(1))
            kind, value, unsure = _guess(stem, t, ctx_, matrices)
        else:
            kind, value, unsure = _guess(glsl_name, t, ctx_, matrices)
        if t.startswith("sampler") and value == "unused":
            unsure = f"a sampler with no likely texture: {unsure}"
        (draft.constants if kind == "constant" else draft.uniforms).append(Entry(key, value, unsure))
    blocks = [(n, blk) for n, blk in members.items() if isinstance(blk, moderngl.UniformBlock)]
    taken = {blk.binding for _, blk in blocks if blk.binding}
    free = (b for b in range(64) if b not in taken)
    for n, blk in blocks:  # a block without a binding qualifier (binding 0) gets a free binding point
        binding = blk.binding if blk.binding or len(blocks) == 1 else next(free)
        draft.blocks.append(_block_text(n, binding, intro.block_members(blk.index), ctx_, matrices))
    return draft


__all__ = ["Draft", "Entry", "draft_profile"]
