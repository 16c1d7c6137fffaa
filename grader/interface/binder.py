"""Binding scene data into a student's program as its interface profile says.

`ProgramMatch` matches a linked program against a profile (its `problems`, and its `notes`: what is accepted
but worth telling the student) and plans what to write where; `Binder` writes a scene's frame and objects
into the program's plain uniforms and std140 blocks. Both are made by `Profile.check` / `Profile.binder`
(grader.interface.files).
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import moderngl
import numpy as np

from grader.core.errors import GraderError
from grader.engine.geometry import ObjectGeometry
from grader.engine.render import scene_matrices
from grader.engine.textures import TextureCache
from grader.interface import std140
from grader.interface.introspect import ProgramInterface, declares, member_type
from grader.interface.vocabulary import SAMPLER_TYPES, FrameContext, ObjectContext, Ref, TextureValue, scene_field
from grader.spec.scene import Scene, SceneObject, active_light_count

if TYPE_CHECKING:
    from grader.interface.files import BlockSpec, Profile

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


def indent(text: str) -> str:
    """`text` with its continuation lines indented under a problem's first line."""
    return text.replace("\n", "\n      ")


@dataclass
class UniformPlan:
    member: moderngl.Uniform
    glsl_type: str
    elements: list[tuple[Ref, ...]]  # per array element: the first is written, the others must equal it
    scope: str


class ProgramMatch:
    """Matches a program against a profile: `problems`, and what to write where."""

    def __init__(self, profile: Profile, ctx: moderngl.Context, program: moderngl.Program,
                 vertex_source: str | None, fragment_source: str | None) -> None:
        self.profile = profile
        self.problems: list[str] = []
        self.notes: list[str] = []  # accepted, but worth telling the student
        self.uniforms: list[UniformPlan] = []
        self.blocks: list[tuple[BlockSpec, moderngl.UniformBlock]] = []
        self.rebind: list[tuple[moderngl.UniformBlock, int]] = []
        members: dict[str, object] = {name: program[name] for name in program}
        intro = ProgramInterface(ctx, program)
        self._attributes(members, vertex_source)
        self._output(intro, fragment_source)
        self._blocks(members, intro, vertex_source, fragment_source)
        self._uniforms(members)

    def _attributes(self, members: dict[str, object], vertex_source: str | None) -> None:
        p = self.profile
        active = {n: m for n, m in members.items() if isinstance(m, moderngl.Attribute) and not n.startswith("gl_")}
        known = {a.name for a in p.attributes.values()}
        unknown = sorted(set(active) - known)
        feeds = ", ".join(f"{a.name} ({'|'.join(a.types)}"
                          + ("" if a.location is None else f", location {a.location}") + ")"
                          for a in p.attributes.values())
        for name in unknown:
            self.problems.append(f"vertex input '{name}' ({member_type(active[name])}) is not one "
                                 f"profile '{p.name}' feeds; it feeds {feeds}")
        for spec in p.attributes.values():
            attr = active.get(spec.name)
            if attr is None and spec.role == "texcoord":
                continue  # optional: a program without textures needs none
            if attr is None:
                declared = declares(vertex_source, "in", spec.name)
                if not declared and (vertex_source is not None or unknown or spec.role == "position"):
                    self.problems.append(f"the vertex shader has no input '{spec.name}' (the {spec.role}): "
                                         f"profile '{p.name}' expects `{spec.decl()}`")
                continue
            t = member_type(attr)
            if t not in spec.types:
                self.problems.append(f"vertex input '{spec.name}' is {t}; profile '{p.name}' feeds the "
                                     f"{spec.role} as {' or '.join(spec.types)}: `{spec.decl()}`")
            if spec.location is not None and attr.location != spec.location:
                self.problems.append(f"vertex input '{spec.name}' is at location {attr.location}; profile "
                                     f"'{p.name}' puts it at location {spec.location}: `{spec.decl()}`")

    def _output(self, intro: ProgramInterface, fragment_source: str | None) -> None:
        spec = self.profile.output
        outputs = intro.outputs()
        found = outputs.get(spec.name)
        if found is None and len(outputs) == 1 and next(iter(outputs.values()))[1] == 0 \
                and spec.location in (None, 0):
            (name, found), = outputs.items()  # the framework binds the only output by location, not by name
            self.notes.append(f"the fragment output is named '{name}', not '{spec.name}' as profile "
                              f"'{self.profile.name}' names it; accepted: its only output at location 0 is the "
                              f"colour whatever its name")
            spec = replace(spec, name=name)
        if found is None:
            if not declares(fragment_source, "out", spec.name):
                others = ", ".join(f"'{n}'" for n in outputs) or "none"
                self.problems.append(f"the fragment shader has no output '{spec.name}' (outputs found: {others}): "
                                     f"profile '{self.profile.name}' expects `{spec.decl()}`")
            return
        if spec.location is not None and found[1] != spec.location:
            self.problems.append(f"fragment output '{spec.name}' is at location {found[1]}; profile "
                                 f"'{self.profile.name}' expects `{spec.decl()}`")
        if found[0] not in ("vec4", "vec3"):
            self.problems.append(f"fragment output '{spec.name}' is {found[0]}; the colour is a vec4 (or vec3)")

    def _blocks(self, members: dict[str, object], intro: ProgramInterface, vs: str | None, fs: str | None) -> None:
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
                declared = declares(vs, "block", spec.name) or declares(fs, "block", spec.name)
                if not declared and (vs is not None or fs is not None or unknown):
                    self.problems.append(f"the program has no uniform block '{spec.name}': profile '{p.name}' "
                                         f"expects\n      {indent(spec.declaration)}")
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

    def _block_layout(self, spec: BlockSpec, block: moderngl.UniformBlock, intro: ProgramInterface) -> None:
        where = f"uniform block '{spec.name}'"
        expected = f"profile '{self.profile.name}' declares it (std140) as\n      {indent(spec.declaration)}"
        if block.size not in (spec.end, spec.size):
            self.problems.append(f"{where} is {block.size} bytes, but the std140 layout of the profile's "
                                 f"block is {spec.size} bytes: {expected}")
            return
        got: dict[str, tuple[str, int, int, int, int, int]] = {}
        for name, info in intro.block_members(block.index).items():
            got[name.removeprefix(spec.name + ".")] = info
        issues = []
        for bl in spec.leaves:
            leaf = bl.leaf
            if leaf.path not in got:
                issues.append(f"no member '{leaf.path}' ({leaf.type} at offset {leaf.offset})")
                continue
            t, size, offset, astride, mstride, row_major = got.pop(leaf.path)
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

    def _uniforms(self, members: dict[str, object]) -> None:
        p = self.profile
        unknown: dict[str, list[str]] = {}  # "u_lights[i].x (vec3)" -> element names; one line per group
        for name, member in members.items():
            if not isinstance(member, moderngl.Uniform) or name.startswith("gl_"):
                continue
            t = member_type(member)
            names = [name] if member.array_length == 1 else [f"{name}[{k}]" for k in range(member.array_length)]
            refs = [p.resolve(n, t) for n in names]
            if member.array_length == 1 and refs[0] is None:
                refs = [p.resolve(f"{name}[0]", t)]
            shown = name if member.array_length == 1 else f"{name}[{member.array_length}]"
            found = [r for r in refs if r is not None]
            if len(found) < len(refs):
                missing = names[[r is None for r in refs].index(True)]
                group = re.sub(r"\[\d+\]", "[i]", missing)
                unknown.setdefault(f"{group}\0{t}", []).append(missing)
                continue
            if not any(found):
                continue  # declared unused: nothing written
            if any(not r for r in found):
                self.problems.append(f"uniform '{shown}': profile '{p.name}' declares some elements unused and "
                                     f"maps others; map them all or none")
                continue
            bad = next((r.quantity for refs_ in found for r in refs_ if t not in r.quantity.types), None)
            if bad is not None:
                what = f"'{bad.name}', which is" if not bad.name.startswith("constant ") else f"{bad.name}, which fits"
                self.problems.append(f"uniform '{shown}' is {t}, but profile '{p.name}' maps it to "
                                     f"{what} {' or '.join(bad.types)}")
                continue
            if t in SAMPLER_TYPES and member.array_length > 1:
                self.problems.append(f"sampler array '{shown}' cannot be bound: profiles bind single samplers")
                continue
            scope = "object" if any(r.quantity.scope == "object" for refs_ in found for r in refs_) else "frame"
            self.uniforms.append(UniformPlan(member, t, found, scope))
        for key, elements in unknown.items():
            pattern, t = key.split("\0")
            shown = elements[0] if len(elements) == 1 else pattern
            count = "" if len(elements) == 1 else f", {len(elements)} of them"
            if t.startswith("sampler") or "sampler" in t:
                maps = [u.display for u in p.uniforms if "sampler2D" in u.types]
                offered = f"it binds {', '.join(repr(m) for m in maps)}" if maps else "it binds no sampler"
                self.problems.append(f"sampler '{shown}' ({t}{count}) cannot be bound: profile '{p.name}' maps no "
                                     f"texture to it ({offered}); map it to a texture quantity such as "
                                     f"'material.diffuse_map' (docs/profiles.md, Textures)")
                continue
            close = close_names(shown, [u.display for u in p.uniforms])
            hint = f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
            self.problems.append(f"uniform '{shown}' ({t}{count}) is not in profile '{p.name}'{hint}")
        if any(not k.split("\0")[1].startswith("sampler") for k in unknown):
            self.problems.append(f"profile '{p.name}' offers: {p.offers()}")


# =========================================================================== binding


class SharedValueError(GraderError):
    """A scene gives the quantities one uniform receives different values: an instructor's error (the profile
    and the assignment's scenes do not fit together), not the student's."""


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (np.ndarray, list, tuple, float, int)) and isinstance(b, (np.ndarray, list, tuple, float, int)):
        x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        return x.shape == y.shape and bool(np.allclose(x, y, rtol=1e-6, atol=1e-9))
    return bool(a == b)


def _show(value: Any) -> str:
    if isinstance(value, (np.ndarray, list, tuple)):
        return "(" + ", ".join(f"{float(x):.6g}" for x in np.asarray(value, dtype=np.float64).ravel()) + ")"
    return str(value)


def shared_value_problem(name: str, refs: tuple[Ref, ...], frame: FrameContext, obj: ObjectContext | None,
                         glsl_type: str, object_index: int | None = None) -> str | None:
    """Why the quantities of one uniform (or block member) `name` differ in this scene, naming the scene and its
    fields, or None if they agree."""
    values = [r.value(frame, obj, glsl_type) for r in refs]
    if all(_same(values[0], v) for v in values[1:]):
        return None
    scene = frame.scene
    if object_index is None and obj is not None:
        object_index = next((k for k, o in enumerate(scene.objects) if o.material == obj.material), None)
    label = scene.objects[object_index].name if object_index is not None else ""
    parts = [f"{r.text} = {_show(v)} (scene field {scene_field(r, object_index, label)})"
             for r, v in zip(refs, values, strict=True)]
    return (f"scene '{scene.name}': '{name}' receives {' and '.join(r.text for r in refs)}, which the profile "
            f"says are equal, but the scene gives " + "; ".join(parts)
            + ". Make the scene's values equal, or map the quantities to separate uniforms")


def uniform_bytes(glsl_type: str, value: Any) -> bytes:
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
                 match: ProgramMatch) -> None:
        self.profile = profile
        self.ctx = ctx
        self.program = program
        self._uniforms = match.uniforms
        self._units: dict[str, int] = {}  # sampler uniform -> texture unit
        for plan in self._uniforms:
            if plan.glsl_type in SAMPLER_TYPES:
                self._units[plan.member.name] = unit = len(self._units)
                plan.member.value = unit
        self.textures = TextureCache(ctx)
        self.notes = list(match.notes)
        self._blocks = match.blocks
        for block, binding in match.rebind:
            block.binding = binding
        self._buffers = {spec.name: ctx.buffer(reserve=max(spec.size, block.size)) for spec, block in self._blocks}
        self._frame: FrameContext | None = None
        self.uniform_values: dict[str, list[Any]] = {}
        self.block_values: dict[str, dict[str, list[Any]]] = {}
        self.block_data: dict[str, bytes] = {}

    def __enter__(self) -> Binder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def release(self) -> None:
        for buf in self._buffers.values():
            buf.release()
        self._buffers.clear()
        self.textures.release()

    def __call__(self, program: moderngl.Program, obj: SceneObject, geometry: ObjectGeometry) -> None:
        if program is not self.program:
            raise GraderError("this binder was made for another program")
        self.bind_object(obj, geometry)

    def bind_scene(self, scene: Scene, size: tuple[int, int] | None = None) -> None:
        """Per-frame data: camera matrices and eye, lights, global ambient, light count."""
        m = scene_matrices(scene, size)
        self._frame = FrameContext(scene, m["view"], m["projection"], active_light_count(scene))
        self._write(scope="frame", obj=None)

    def bind_object(self, obj: SceneObject, geometry: ObjectGeometry) -> None:
        """Per-object data: model matrices and material (and rebinds every block buffer)."""
        if self._frame is None:
            raise GraderError("Binder.bind_scene must be called before bind_object")
        self._write(scope="object", obj=ObjectContext(geometry.model, geometry.model_it, obj.material))

    def scene_problems(self, scene: Scene) -> list[str]:
        """Where `scene` gives different values to the quantities one of the program's names receives (an
        instructor's error: the scene does not fit the profile); empty if it fits. Only names the program uses
        count: a profile may map more than a program declares."""

        shared: list[tuple[str, tuple[Ref, ...], str]] = []
        for plan in self._uniforms:
            for k, refs in enumerate(plan.elements):
                if len(refs) > 1:
                    suffix = f"[{k}]" if len(plan.elements) > 1 else ""
                    shared.append((plan.member.name + suffix, refs, plan.glsl_type))
        for spec, _block in self._blocks:
            for bl in spec.leaves:
                for k, leaf_refs in enumerate(bl.quantities):
                    if leaf_refs is not None and len(leaf_refs) > 1:
                        suffix = f"[{k}]" if bl.leaf.array > 1 else ""
                        shared.append((f"{spec.name}.{bl.leaf.path.removesuffix('[0]')}{suffix}", leaf_refs,
                                       bl.leaf.type))
        return shared_problems(scene, shared)

    def _value(self, refs: tuple[Ref, ...], obj: ObjectContext | None, glsl_type: str, name: str) -> Any:
        if self._frame is None:
            raise GraderError("Binder.bind_scene must be called first")
        value = refs[0].value(self._frame, obj, glsl_type)
        if len(refs) > 1:
            problem = shared_value_problem(name, refs, self._frame, obj, glsl_type)
            if problem:
                raise SharedValueError(problem)
        return value

    def _write(self, scope: str, obj: ObjectContext | None) -> None:
        for plan in self._uniforms:
            if plan.scope != scope:
                continue
            values = [self._value(refs, obj, plan.glsl_type, plan.member.name) for refs in plan.elements]
            if plan.glsl_type in SAMPLER_TYPES:
                texture: TextureValue = values[0]
                self.textures.get(texture.spec, texture.colour).use(location=self._units[plan.member.name])
            else:
                plan.member.write(b"".join(uniform_bytes(plan.glsl_type, v) for v in values))
            self.uniform_values[plan.member.name] = values
        for spec, _block in self._blocks:
            if spec.scope == scope:
                record = self.block_values.setdefault(spec.name, {})
                items = []
                for bl in spec.leaves:
                    values = [None if refs is None else self._value(refs, obj, bl.leaf.type,
                                                                    f"{spec.name}.{bl.leaf.path}")
                              for refs in bl.quantities]
                    items.append((bl.leaf, values))
                    record[bl.leaf.path] = values
                data = std140.pack(self._buffers[spec.name].size, items)
                self._buffers[spec.name].write(data)
                self.block_data[spec.name] = data
            self._buffers[spec.name].bind_to_uniform_block(spec.binding)


def scene_problems(profile: Profile, scene: Scene) -> list[str]:
    """Every name of `profile` that receives several quantities (`lightColor = ["light[0].diffuse",
    "light[0].specular"]`) to which `scene` gives different values: what grading this scene through the profile
    would get wrong. Needs no GL."""
    from grader.interface.vocabulary import MAX_LIGHTS

    shared: list[tuple[str, tuple[Ref, ...], str]] = []
    for spec in profile.uniforms:
        if max([len(spec.quantities)] + [len(r) for _, r in spec.by_type]) < 2:
            continue
        names = [spec.key.replace("{i}", str(i)) for i in range(MAX_LIGHTS)] if "{i}" in spec.key else [spec.key]
        for name in names:
            types: list[str | None] = [t for t, _ in spec.by_type] or [None]
            for glsl_type in types:
                refs = spec.match(name, glsl_type)
                if refs and len(refs) > 1:
                    shared.append((name, refs, glsl_type or refs[0].quantity.types[0]))
    for block in profile.blocks:
        for bl in block.leaves:
            for k, refs in enumerate(bl.quantities):
                if refs is not None and len(refs) > 1:
                    suffix = f"[{k}]" if bl.leaf.array > 1 else ""
                    shared.append((f"{block.name}.{bl.leaf.path.removesuffix('[0]')}{suffix}", refs, bl.leaf.type))
    return shared_problems(scene, shared)


def shared_problems(scene: Scene, shared: list[tuple[str, tuple[Ref, ...], str]]) -> list[str]:
    """For each uniform that feeds several quantities (name, its refs, its GLSL type): the first place (the
    frame, or an object for per-object quantities) where `scene` gives them different values."""
    from grader.engine.geometry import object_geometry

    if not shared:  # nothing to disagree
        return []
    m = scene_matrices(scene)
    frame = FrameContext(scene, m["view"], m["projection"], active_light_count(scene))
    objects: list[tuple[int | None, ObjectContext | None]] = [
        (j, ObjectContext(g.model, g.model_it, o.material)) for j, o in enumerate(scene.objects)
        for g in [object_geometry(o)]]
    problems: list[str] = []
    for name, refs, glsl_type in shared:
        per_object = any(r.quantity.scope == "object" for r in refs)
        targets: list[tuple[int | None, ObjectContext | None]] = objects if per_object else [(None, None)]
        for object_index, obj in targets:
            problem = shared_value_problem(name, refs, frame, obj, glsl_type, object_index=object_index)
            if problem:
                problems.append(problem)
                break
    return problems
