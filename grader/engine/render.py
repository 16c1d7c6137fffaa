"""Headless rendering of scenes into float32 framebuffers.

Images come back as float32 arrays with row 0 at the top, so NaN, Inf and values outside [0, 1] that a
shader writes stay visible. Coverage (which pixels some geometry reached) is read from the depth buffer, so
it does not depend on the alpha a shader writes. 8-bit only happens when a PNG is written.
"""

from __future__ import annotations

import hashlib
import weakref
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import moderngl
import numpy as np

from grader.core import timing
from grader.engine.geometry import ObjectGeometry, object_geometry
from grader.engine.gl import shared_context
from grader.engine.shaders import REFERENCE_DIR, Defines, ProgramCache, reference_defines
from grader.engine.textures import TextureCache
from grader.spec.scene import LightingModel, Scene, SceneObject, active_light_count

CLEAR_COLOUR = (0.0, 0.0, 0.0, 0.0)


COLOUR_DTYPES = ("f4", "f1")
"""Colour attachment formats: "f4" float32 (NaN, Inf and values outside [0, 1] stay visible; the default),
"f1" 8-bit unsigned normalised (what a course framework's default framebuffer stores; read back as k / 255)."""

MAX_CACHED_TARGETS = 8
"""Framebuffers a Renderer keeps for reuse (keyed by size, samples, outputs and format; least recently used
go first): reallocating them per render costs about a tenth of a small scene's render on llvmpipe."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered image: `colour` (H, W, 4) float32 and `coverage` (H, W) bool, row 0 at the top.

    Frames compare by identity. `prepared(mode)` is the image made ready for comparisons
    (grader.imaging.compare.prepare), computed once per frame and mode and kept as long as the frame lives.
    """

    colour: np.ndarray
    coverage: np.ndarray

    @property
    def rgb(self) -> np.ndarray:
        return self.colour[..., :3]

    def prepared(self, mode: str = "reference"):
        """grader.imaging.compare.prepare(self.rgb, self.coverage, mode), memoised for this frame."""
        from grader.imaging.compare import prepare, with_mode

        memo = _PREPARED.setdefault(self, {})
        if mode not in memo:  # from another role's, when there is one: its buffers, or a copy
            memo[mode] = with_mode(next(iter(memo.values())), mode) if memo else prepare(self.rgb, self.coverage, mode)
        return memo[mode]


    def prepared_if_made(self, mode: str = "reference"):
        """prepared(mode) if it was made already, else None (nothing is computed)."""
        return _PREPARED.get(self, {}).get(mode)

    def digest(self) -> str:
        """A digest of what the frame is (what data derived from it is stored under), memoised: of the name it was
        given (`name`), else of its pixels and coverage."""
        found = _DIGESTS.get(self)
        if found is None:
            h = hashlib.blake2b(digest_size=16)
            h.update(np.ascontiguousarray(self.colour).tobytes())
            h.update(np.packbits(self.coverage).tobytes())
            found = _DIGESTS[self] = h.hexdigest()
        return found

    def name(self, text: str) -> Frame:
        """Give the frame a name that determines its pixels (a render cache key): its digest is then the name's,
        without reading a pixel, in every process that names it so. A frame digested already keeps its digest."""
        if self not in _DIGESTS:
            _DIGESTS[self] = "named " + hashlib.blake2b(text.encode(), digest_size=16).hexdigest()
        return self


_PREPARED: weakref.WeakKeyDictionary[Frame, dict] = weakref.WeakKeyDictionary()
_DIGESTS: weakref.WeakKeyDictionary[Frame, str] = weakref.WeakKeyDictionary()


def scene_matrices(scene: Scene, size: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
    """View, projection and their product (world -> clip), float64."""
    w, h = size or (scene.image.width, scene.image.height)
    view = scene.camera.view_matrix()
    projection = scene.camera.projection_matrix(w / h)
    return {"view": view, "projection": projection, "view_projection": projection @ view}


def _gl(m: np.ndarray) -> np.ndarray:
    """A matrix in GL's column-major float32 layout."""
    return np.ascontiguousarray(np.asarray(m, dtype=np.float64).T, dtype=np.float32)


def set_uniform(program: moderngl.Program, name: str, value) -> bool:
    """Write a uniform if the program has it (the compiler drops unused ones); True if written."""
    member = program.get(name, None)
    if member is None:
        return False
    if not isinstance(member, moderngl.Uniform):
        raise TypeError(f"{name!r} is a {type(member).__name__} of the program, not a uniform")
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 2:
        member.write(_gl(arr).tobytes())
    elif isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        member.value = int(value)
    else:
        member.value = tuple(float(x) for x in arr.ravel()) if arr.ndim else float(arr)
    return True


class Renderer:
    """Draws scenes with any program into offscreen float framebuffers; owns GPU buffers and programs.

    GL objects are released by `release()` (or by leaving the `with` block), never by the garbage collector.
    """

    def __init__(self, ctx: moderngl.Context | None = None, *, samples: int = 0, colour_dtype: str = "f4",
                 programs: ProgramCache | None = None) -> None:
        if colour_dtype not in COLOUR_DTYPES:
            raise ValueError(f"colour_dtype must be one of {COLOUR_DTYPES}, got {colour_dtype!r}")
        if programs is not None and ctx is None:
            raise ValueError("a shared program cache needs the context it was made on")
        self.ctx = ctx or shared_context()  # never released here: the process's context outlives a renderer
        self.samples = samples
        self.colour_dtype = colour_dtype
        """Format of the colour attachment of reference and student renders (see COLOUR_DTYPES)."""
        self._owns_programs = programs is None
        self.programs = programs or ProgramCache(self.ctx)
        """Compiled reference programs; a cache passed in is shared with other renderers on the same context
        and released by its owner, not by release()."""
        # GL's framebuffer 0: bound before a target is released, so that moderngl never rebinds a deleted one
        self._idle_fbo = self.ctx.detect_framebuffer(0)
        self._buffers: dict[str, tuple[moderngl.Buffer, moderngl.Buffer, moderngl.Buffer, moderngl.Buffer, int]] = {}
        self.textures = TextureCache(self.ctx)
        """GL textures of scene lighting maps (grader.engine.textures), released by release()."""
        self._targets: OrderedDict[tuple, _Target] = OrderedDict()

    @property
    def settings(self) -> tuple:
        """What, besides the scene and program, decides a render's pixels: (samples, colour_dtype)."""
        return (self.samples, self.colour_dtype)

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def release(self) -> None:
        self._idle_fbo.use()
        for t in self._targets.values():
            t.release()
        self._targets.clear()
        if self._owns_programs:
            self.programs.release()
        for *buffers, _ in self._buffers.values():
            for buffer in buffers:
                buffer.release()
        self._buffers.clear()
        self.textures.release()

    # --- framebuffers ----------------------------------------------------------------------------------

    @contextmanager
    def target(self, size: tuple[int, int], *, samples: int = 0, outputs: int = 1, dtype: str = "f4"
               ) -> Iterator[Callable[[], list[np.ndarray] | tuple]]:
        """A cleared framebuffer with `outputs` RGBA attachments of format `dtype` (COLOUR_DTYPES) and
        depth; yields a read-back function returning ([colour arrays, float32], coverage) with row 0 at
        the top. Framebuffers are reused between calls.

        `samples` per pixel: up to the context's MSAA maximum by multisampling (resolved on read-back); more
        by supersampling on top (see :func:`sampling`): rendered k times larger each way, read back as the
        mean of each k x k block, covered where any of it is.
        """
        ctx = self.ctx
        msaa, factor = sampling(samples, ctx.max_samples)
        if dtype not in COLOUR_DTYPES:
            raise ValueError(f"dtype must be one of {COLOUR_DTYPES}, got {dtype!r}")
        key = (tuple(size), msaa, factor, outputs, dtype)
        target = self._targets.pop(key, None)
        if target is None:
            with timing.stage("render"):
                target = _Target(ctx, (size[0], size[1]), msaa, factor, outputs, dtype)
        try:
            with timing.stage("render"):
                target.fbo.use()
                target.fbo.clear(*CLEAR_COLOUR, depth=1.0)
                ctx.enable(moderngl.DEPTH_TEST)
                ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
            yield target.read
        finally:
            self._idle_fbo.use()
            nested = self._targets.pop(key, None)  # a nested call with the same key made (and kept) its own
            if nested is not None:
                nested.release()
            self._targets[key] = target  # most recently used last
            while len(self._targets) > MAX_CACHED_TARGETS:
                self._targets.popitem(last=False)[1].release()

    # --- drawing -------------------------------------------------------------------------------------------

    def _mesh_buffers(self, geometry: ObjectGeometry):
        key = geometry.key
        if key not in self._buffers:
            mesh = geometry.mesh
            self._buffers[key] = (self.ctx.buffer(mesh.positions.astype("f4").tobytes()),
                                  self.ctx.buffer(mesh.normals.astype("f4").tobytes()),
                                  self.ctx.buffer(mesh.texcoords.astype("f4").tobytes()),
                                  self.ctx.buffer(mesh.indices.astype("u4").tobytes()),
                                  mesh.indices.size)
        return self._buffers[key]

    def draw_objects(self, scene: Scene, program: moderngl.Program,
                     bind: Callable[[moderngl.Program, SceneObject, ObjectGeometry], None], *,
                     attributes: Sequence[str] = ("position", "normal", "texcoord"),
                     extra_buffers: Callable[[ObjectGeometry], Sequence[tuple]] | None = None) -> None:
        """Draw every object of `scene` with `program`; `bind` writes the per-object uniforms.

        `attributes` names the program's position, normal and (optional) texture-coordinate inputs (a profile
        may call them otherwise); positions are fed as vec3, so a `vec4` input gets w = 1.
        """
        with timing.stage("render"):
            for obj in scene.objects:
                geometry = object_geometry(obj)
                vbo_p, vbo_n, vbo_t, ibo, count = self._mesh_buffers(geometry)
                content = [(vbo_p, "3f", attributes[0]), (vbo_n, "3f", attributes[1])]
                if len(attributes) > 2:
                    content.append((vbo_t, "2f", attributes[2]))
                content = [c for c in content if c[2] in program]
                extras = list(extra_buffers(geometry)) if extra_buffers else []
                vao = self.ctx.vertex_array(program, content + extras, ibo)
                try:
                    bind(program, obj, geometry)
                    vao.render(moderngl.TRIANGLES, vertices=count)
                finally:
                    vao.release()
                    for buf, *_ in extras:
                        buf.release()
            if timing.active():
                self.ctx.finish()  # the rasteriser's time counts as render, not readback

    def render_reference(self, scene: Scene, model: LightingModel | None = None, *,
                         size: tuple[int, int] | None = None, samples: int | None = None,
                         extra_defines: Defines | Mapping[str, object] = ()) -> Frame:
        """Render `scene` with the reference program specialised to its effects.

        `extra_defines` are added to the reference's defines (e.g. a MISTAKE_ define: grader/mistakes.py);
        the program is `self.programs.get(REFERENCE files, reference_defines + extra_defines)`, so a caller
        may fetch the same program first to bind uniforms the variant adds.
        """
        model = model or scene.default_model
        size = size or (scene.image.width, scene.image.height)
        if extra_defines:
            program = self.programs.get(REFERENCE_DIR / "reference.vert", REFERENCE_DIR / "reference.frag",
                                        {**dict(reference_defines(scene, model)), **dict(extra_defines)})
        else:
            program = self.programs.reference(scene, model)
        bind_scene_uniforms(program, scene, size)
        with self.target(size, samples=self.samples if samples is None else samples,
                         dtype=self.colour_dtype) as read:
            self.draw_objects(scene, program, self.reference_binder(scene))
            (colour,), coverage = read()
        return Frame(colour, coverage)

    def reference_binder(self, scene: Scene) -> Callable[[moderngl.Program, SceneObject, ObjectGeometry], None]:
        """How a reference program binds each object of `scene`: its transforms and material, and its lighting
        maps when the scene is textured."""
        if not scene.textured:
            return bind_reference_object

        def bind(program: moderngl.Program, obj: SceneObject, geometry: ObjectGeometry) -> None:
            bind_reference_maps(self.textures, program, scene, obj)
            bind_reference_object(program, obj, geometry)
        return bind


def sampling(samples: int, max_samples: int) -> tuple[int, int]:
    """(MSAA samples, supersampling factor k) giving `samples` per pixel: MSAA alone up to `max_samples`
    (0 = off), else MSAA m with k x k supersampling, m * k * k == samples (16 on a 4x MSAA driver: 4 x 2x2).
    ValueError if no such split exists."""
    if samples <= 1:
        return 0, 1
    if samples <= max_samples:
        return samples, 1
    for k in range(2, 9):
        m, rest = divmod(samples, k * k)
        if rest == 0 and 1 <= m <= max(max_samples, 1):
            return (m if m > 1 else 0), k
    raise ValueError(f"{samples} samples per pixel: need at most {max_samples} (this driver's MSAA) or "
                     f"m * k * k with m <= {max_samples}")


class _Target:
    """One reusable framebuffer (and its resolve framebuffer when multisampled), `factor` times the size."""

    def __init__(self, ctx: moderngl.Context, size: tuple[int, int], samples: int, factor: int, outputs: int,
                 dtype: str):
        self.ctx, self.size, self.samples, self.factor = ctx, size, samples, factor
        self.outputs, self.dtype = outputs, dtype
        self._objects: list = []
        full = (size[0] * factor, size[1] * factor)
        colours = [self._new(ctx.renderbuffer, full, 4, samples=samples, dtype=dtype) for _ in range(outputs)]
        self.fbo = self._new(ctx.framebuffer, colours, self._new(ctx.depth_renderbuffer, full, samples=samples))
        self.resolved = self.fbo
        if samples:
            resolved = [self._new(ctx.renderbuffer, full, 4, dtype=dtype) for _ in range(outputs)]
            self.resolved = self._new(ctx.framebuffer, resolved, self._new(ctx.depth_renderbuffer, full))

    def _new(self, kind, *args, **kw):
        obj = kind(*args, **kw)
        self._objects.append(obj)
        return obj

    def read(self) -> tuple[list[np.ndarray], np.ndarray]:
        with timing.stage("readback"):
            if self.samples:
                self.ctx.copy_framebuffer(self.resolved, self.fbo)
            k = self.factor
            w, h = self.size[0] * k, self.size[1] * k
            src = self.resolved
            if self.dtype == "f1":
                images = [(np.frombuffer(src.read(components=4, attachment=i, dtype="f1"), np.uint8)
                           .reshape(h, w, 4)[::-1].astype(np.float32) / np.float32(255.0))
                          for i in range(self.outputs)]
            else:
                images = [np.frombuffer(src.read(components=4, attachment=i, dtype="f4"), np.float32)
                          .reshape(h, w, 4)[::-1].copy() for i in range(self.outputs)]
            depth = np.frombuffer(src.read(components=1, attachment=-1, dtype="f4"), np.float32).reshape(h, w)
            covered = depth[::-1] < 1.0
            if k > 1:
                images = [np.ascontiguousarray(im.reshape(h // k, k, w // k, k, 4).mean(axis=(1, 3), dtype=np.float32))
                          for im in images]
                covered = np.asarray(covered.reshape(h // k, k, w // k, k).any(axis=(1, 3)))
            return images, covered

    def release(self) -> None:
        for obj in reversed(self._objects):
            obj.release()
        self._objects.clear()


def bind_scene_uniforms(program: moderngl.Program, scene: Scene, size: tuple[int, int]) -> None:
    """Camera, global ambient and lights, in the reference's world-space uniform interface."""
    set_uniform(program, "u_view_projection", scene_matrices(scene, size)["view_projection"])
    set_uniform(program, "u_eye_position", scene.camera.eye)
    set_uniform(program, "u_global_ambient", scene.global_ambient)
    for i, light in enumerate(scene.lights[: active_light_count(scene)]):
        p = f"u_lights[{i}]."
        set_uniform(program, p + "position", light.position_w)
        set_uniform(program, p + "ambient", light.ambient)
        set_uniform(program, p + "diffuse", light.diffuse)
        set_uniform(program, p + "specular", light.specular)
        set_uniform(program, p + "spot_direction", light.spot_direction or (0.0, 0.0, -1.0))
        set_uniform(program, p + "spot_exponent", light.spot_exponent)
        set_uniform(program, p + "spot_cos_cutoff", light.spot_cos_cutoff)
        set_uniform(program, p + "spot_cos_inner", light.spot_cos_inner)  # a smooth spot edge only
        set_uniform(program, p + "attenuation", light.attenuation)


def bind_reference_maps(textures: TextureCache, program: moderngl.Program, scene: Scene, obj: SceneObject) -> None:
    """The object's lighting maps (white where it has none) on texture units 0, 1, 2: ambient, diffuse,
    specular (the reference's HAS_TEXTURES samplers)."""
    for unit, (kind, name) in enumerate(zip(("ambient", "diffuse", "specular"), obj.material.maps, strict=True)):
        textures.get(scene.textures[name] if name is not None else None).use(location=unit)
        sampler = program.get(f"u_{kind}_map", None)
        if isinstance(sampler, moderngl.Uniform):
            sampler.value = unit


def bind_reference_object(program: moderngl.Program, obj: SceneObject, geometry: ObjectGeometry) -> None:
    set_uniform(program, "u_model", geometry.model)
    set_uniform(program, "u_model_it", geometry.model_it)
    m = obj.material
    set_uniform(program, "u_material.ambient", m.ambient)
    set_uniform(program, "u_material.diffuse", m.diffuse)
    set_uniform(program, "u_material.specular", m.specular)
    set_uniform(program, "u_material.shininess", m.shininess)
