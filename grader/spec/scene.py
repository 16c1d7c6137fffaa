"""Scene files (`scenes/*.toml`) parsed and validated into typed, immutable objects.

Conventions (units and spaces are in the field names):
- every position, direction and the camera live in world space;
- angles are in degrees (`fov_y_deg`, `rotate_deg`, `spot_cutoff_deg`), colours are linear RGB in [0, 1];
- a directional light is given by `to_light`, the direction from the surface towards the light (the lab
  framework's `position.xyz` with w = 0); point and spot lights by `position`;
- `spot_direction` is where the spot points; `spot_cutoff_deg` is the cone's half-angle (the outer cone of a
  smooth spot edge, `spot_inner_deg` its inner cone: grader/spec/conventions.py).
- directions (`to_light`, `spot_direction`) may be written as any non-zero vector; parsing normalises them, so
  the reference, the oracle and every profile hand the same unit vectors on (as a course framework does).
- textures (`[textures.NAME]`: a constant colour, a checker, or a PNG beside the scene file) are lighting maps:
  a material's `ambient_map`, `diffuse_map` and `specular_map` multiply its colours at each point by the map's
  texel at the point's texture coordinates (bilinear, repeating; grader.engine.textures).
"""

from __future__ import annotations

import hashlib
import math
from enum import Enum
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from grader.core.errors import InputError, SceneError
from grader.core.resources import builtin_or_file, data_dir
from grader.core.tomlfile import read_toml
from grader.core.validation import field_messages
from grader.spec.conventions import LECTURE, Conventions

SCENES_DIR = data_dir("scenes")

FLOAT32_MAX = float(np.finfo(np.float32).max)


def _float32(value: float) -> float:
    if not abs(value) <= FLOAT32_MAX:
        raise ValueError(f"{value:g} is outside the float32 range (|x| <= {FLOAT32_MAX:.4g}) the shaders receive")
    return value


GLFloat = Annotated[float, AfterValidator(_float32)]
"""A number the shaders receive as a float32: finite (no inf or nan, which TOML can write; see _Strict) and in
its range."""
Vec3 = tuple[GLFloat, GLFloat, GLFloat]
Colour = Annotated[tuple[
    Annotated[GLFloat, Field(ge=0.0)], Annotated[GLFloat, Field(ge=0.0)], Annotated[GLFloat, Field(ge=0.0)]
], Field(description="linear RGB, each channel >= 0 (sums may exceed 1)")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Effect(str, Enum):
    """What a scene asks the lighting to simulate; each one switches code on in the reference shaders."""

    AMBIENT = "ambient"
    DIFFUSE = "diffuse"
    SPECULAR = "specular"
    POSITIONAL = "positional"  # at least one point or spot light (L depends on the surface point)
    SPOT = "spot"
    ATTENUATION = "attenuation"
    MULTIPLE_LIGHTS = "multiple_lights"


class Shading(str, Enum):
    FLAT = "flat"  # lighting per vertex, no interpolation (GL's default provoking vertex: the last)
    GOURAUD = "gouraud"  # lighting per vertex, colours interpolated
    PHONG = "phong"  # lighting per fragment from interpolated position and normal


class SpecularModel(str, Enum):
    PHONG = "phong"  # R = reflect(-L, N), factor = max(R.V, 0)^s
    BLINN_PHONG = "blinn-phong"  # H = normalize(L + V), factor = max(N.H, 0)^s


class LightingModel(_Strict):
    """A shading frequency and a specular model, written `SHADING[/SPECULAR]`, e.g. `gouraud/phong`, and the
    lighting conventions the formulas follow (grader/spec/conventions.py; the lecture's unless an assignment
    says otherwise). `str()` names the conventions that differ from the lecture's, so every cache keyed by it
    tells them apart: `phong/blinn-phong, specular_gating=none` (no brackets: rich would read them as markup)."""

    shading: Shading = Shading.PHONG
    specular: SpecularModel = SpecularModel.BLINN_PHONG
    conventions: Conventions = LECTURE

    @classmethod
    def parse(cls, text: str) -> "LightingModel":
        shading, _, specular = text.strip().lower().partition("/")
        try:
            return cls(shading=Shading(shading), specular=SpecularModel(specular or "blinn-phong"))
        except ValueError:
            raise SceneError(
                f"unknown lighting model '{text}': expected SHADING[/SPECULAR] with SHADING one of "
                f"{[s.value for s in Shading]} and SPECULAR one of {[s.value for s in SpecularModel]}",
                field="model",
            ) from None

    @property
    def name(self) -> str:
        """`SHADING/SPECULAR` alone (what the model report names)."""
        return f"{self.shading.value}/{self.specular.value}"

    def __str__(self) -> str:
        return _model_text(self.name, self.conventions)  # the caches' keys: asked often


@lru_cache(maxsize=256)
def _model_text(name: str, conventions: Conventions) -> str:
    changed = conventions.describe()
    return f"{name}, {changed}" if changed else name


def all_models(effects: frozenset[Effect], conventions: Conventions = LECTURE) -> list[LightingModel]:
    """Every lighting model that makes a difference for a scene with these effects (under `conventions`)."""
    speculars = list(SpecularModel) if Effect.SPECULAR in effects else [SpecularModel.BLINN_PHONG]
    return [LightingModel(shading=sh, specular=sp, conventions=conventions) for sh in Shading for sp in speculars]


def _check_model_name(text: str) -> str:
    try:
        LightingModel.parse(text)
    except SceneError as err:
        raise ValueError(err.detail) from None
    return text


ModelName = Annotated[str, AfterValidator(_check_model_name)]
"""A lighting model written SHADING[/SPECULAR], validated where a data file names it."""


class ImageSize(_Strict):
    width: int = Field(256, ge=1, le=4096, description="pixels")
    height: int = Field(256, ge=1, le=4096, description="pixels")


class Camera(_Strict):
    eye: Vec3 = (0.0, 0.0, 5.0)
    target: Vec3 = (0.0, 0.0, 0.0)
    up: Vec3 = (0.0, 1.0, 0.0)
    fov_y_deg: GLFloat = Field(45.0, gt=0.0, lt=180.0)
    near: GLFloat = Field(0.1, gt=0.0)
    far: GLFloat = Field(100.0, gt=0.0)

    @model_validator(mode="after")
    def _check(self) -> "Camera":
        if not self.far > self.near:
            raise ValueError(f"far ({self.far}) must be greater than near ({self.near})")
        forward = np.subtract(self.target, self.eye)
        if not np.linalg.norm(forward) > 0:
            raise ValueError("eye and target must differ")
        if not np.linalg.norm(np.cross(forward, self.up)) > 1e-12 * np.linalg.norm(forward):
            raise ValueError("up must not be parallel to the viewing direction")
        return self

    def view_matrix(self) -> np.ndarray:
        """World -> eye (camera looks down -z), float64, column vectors (M @ p)."""
        eye = np.asarray(self.eye, float)
        f = np.subtract(self.target, eye)
        f /= np.linalg.norm(f)
        s = np.cross(f, self.up)
        s /= np.linalg.norm(s)
        u = np.cross(s, f)
        m = np.identity(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -m[:3, :3] @ eye
        return m

    def projection_matrix(self, aspect: float) -> np.ndarray:
        """Eye -> clip, OpenGL conventions (depth -1..1), float64."""
        t = 1.0 / math.tan(math.radians(self.fov_y_deg) / 2.0)
        n, f = self.near, self.far
        m = np.zeros((4, 4))
        m[0, 0], m[1, 1] = t / aspect, t
        m[2, 2], m[2, 3] = (f + n) / (n - f), 2.0 * f * n / (n - f)
        m[3, 2] = -1.0
        return m


class SphereMesh(_Strict):
    kind: Literal["sphere"]
    stacks: int = Field(32, ge=2, le=2048)
    slices: int = Field(64, ge=3, le=4096)
    normals: Literal["smooth", "faceted"] = "smooth"


class PawnMesh(_Strict):
    kind: Literal["pawn"]
    tessellation: int = Field(48, ge=3, le=2048)
    normals: Literal["smooth", "faceted"] = "smooth"


class PlaneMesh(_Strict):
    kind: Literal["plane"]
    size: GLFloat = Field(2.0, gt=0.0)
    tessellation: int = Field(1, ge=1, le=2048, description="quads per side")
    normals: Literal["smooth", "faceted"] = "smooth"


class CubeMesh(_Strict):
    kind: Literal["cube"]
    size: GLFloat = Field(2.0, gt=0.0)
    tessellation: int = Field(1, ge=1, le=512, description="quads per face side")
    normals: Literal["smooth", "faceted"] = "faceted"


class TorusMesh(_Strict):
    kind: Literal["torus"]
    major_radius: GLFloat = Field(1.0, gt=0.0)
    minor_radius: GLFloat = Field(0.35, gt=0.0)
    tessellation: int = Field(32, ge=3, le=2048)
    normals: Literal["smooth", "faceted"] = "smooth"


class InlineMesh(_Strict):
    """Triangles given in the file; zero-area triangles and zero-length normals are allowed on purpose."""

    kind: Literal["inline"]
    positions: list[Vec3]
    normals: list[Vec3]
    indices: list[tuple[int, int, int]]
    texcoords: list[tuple[GLFloat, GLFloat]] | None = Field(None, description="(u, v) per vertex; default (0, 0)")


MeshSpec = Annotated[
    SphereMesh | PawnMesh | PlaneMesh | CubeMesh | TorusMesh | InlineMesh, Field(discriminator="kind")
]


class ConstantTexture(_Strict):
    """One colour everywhere (a 1 x 1 texture)."""

    kind: Literal["constant"]
    colour: Colour = (1.0, 1.0, 1.0)


class CheckerTexture(_Strict):
    """`squares` x `squares` squares alternating between two colours, the first at (u, v) = (0, 0), each square
    `texels` x `texels` texels (bilinear filtering blurs a square's edge over one texel)."""

    kind: Literal["checker"]
    squares: int = Field(8, ge=1, le=256, description="squares per side")
    texels: int = Field(4, ge=1, le=64, description="texels per square side")
    colours: tuple[Colour, Colour] = ((1.0, 1.0, 1.0), (0.2, 0.2, 0.2))


class PngTexture(_Strict):
    """A PNG file beside the scene file (a relative `file` is relative to the scene's folder); RGB values are
    taken as linear, like the scene's colours; alpha is ignored. Row 0 of the image is v = 1 (the top)."""

    kind: Literal["png"]
    file: str
    digest: str = Field("", description="sha256 of the file: filled in when the scene is read (part of the "
                        "scene's identity, so a changed image is a changed scene)")

    @model_validator(mode="after")
    def _read(self) -> "PngTexture":
        from grader.imaging.images import load_png  # a readable PNG or an error naming the file

        path = Path(self.file)
        if not path.is_file():
            raise ValueError(f"no such PNG file: {self.file}")
        try:
            load_png(path)
        except InputError as err:
            raise ValueError(f"{self.file}: {err.detail}") from None
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        if self.digest and self.digest != digest:
            raise ValueError(f"{self.file} changed since the scene was read (digest {self.digest[:12]}...)")
        object.__setattr__(self, "digest", digest)
        return self


TextureSpec = Annotated[ConstantTexture | CheckerTexture | PngTexture, Field(discriminator="kind")]
MAP_KINDS = ("ambient", "diffuse", "specular")


class Material(_Strict):
    ambient: Colour = (0.2, 0.2, 0.2)
    diffuse: Colour = (0.8, 0.8, 0.8)
    specular: Colour = (0.0, 0.0, 0.0)
    shininess: GLFloat = Field(32.0, ge=0.0, le=1e6, description="Phong exponent s; 0 means factor 1 where lit")
    ambient_map: str | None = Field(None, description="a texture of the scene's [textures]: multiplies `ambient`")
    diffuse_map: str | None = Field(None, description="a texture of the scene's [textures]: multiplies `diffuse`")
    specular_map: str | None = Field(None, description="a texture of the scene's [textures]: multiplies `specular`")

    @property
    def maps(self) -> tuple[str | None, str | None, str | None]:
        """(ambient_map, diffuse_map, specular_map)."""
        return self.ambient_map, self.diffuse_map, self.specular_map


class Transform(_Strict):
    """model = translate * rotate_z * rotate_y * rotate_x * scale (scale applied first)."""

    translate: Vec3 = (0.0, 0.0, 0.0)
    rotate_deg: Vec3 = (0.0, 0.0, 0.0)
    scale: Vec3 = (1.0, 1.0, 1.0)

    @field_validator("scale", mode="before")
    @classmethod
    def _uniform_scale(cls, v: object) -> object:
        return (v, v, v) if isinstance(v, (int, float)) else v

    @field_validator("scale")
    @classmethod
    def _nonzero(cls, v: Vec3) -> Vec3:
        if any(not abs(c) > 0 for c in v):
            raise ValueError("every scale component must be non-zero (the normal matrix needs an inverse)")
        return v

    def matrix(self) -> np.ndarray:
        """Object -> world, float64."""
        ax, ay, az = (math.radians(a) for a in self.rotate_deg)

        def rot(axis: int, a: float) -> np.ndarray:
            c, s = math.cos(a), math.sin(a)
            i, j = [(1, 2), (2, 0), (0, 1)][axis]
            r = np.identity(4)
            r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
            return r

        t = np.identity(4)
        t[:3, 3] = self.translate
        return t @ rot(2, az) @ rot(1, ay) @ rot(0, ax) @ np.diag([*self.scale, 1.0])


class SceneObject(_Strict):
    name: str = ""
    mesh: MeshSpec
    transform: Transform = Transform()
    material: Material = Material()


def _unit(v: Vec3 | None) -> Vec3 | None:
    """`v` scaled to unit length in float64 (scaled by its largest component first, so neither tiny nor huge
    components under- or overflow); the zero vector is an error."""
    if v is None:
        return None
    a = np.asarray(v, dtype=np.float64)
    m = float(np.abs(a).max())
    if not m > 0:
        raise ValueError("must not be the zero vector (it is a direction)")
    a = a / m
    x, y, z = (float(c) for c in a / math.sqrt(float(a @ a)))
    return (x, y, z)


class Light(_Strict):
    type: Literal["directional", "point", "spot"]
    to_light: Vec3 | None = Field(None, description="directional only: world-space direction towards the light "
                                  "(any non-zero length; stored normalised)")
    position: Vec3 | None = Field(None, description="point and spot: world-space position")
    ambient: Colour = (0.0, 0.0, 0.0)
    diffuse: Colour = (1.0, 1.0, 1.0)
    specular: Colour = (1.0, 1.0, 1.0)
    spot_direction: Vec3 | None = Field(None, description="spot only: world-space direction the cone points "
                                        "(any non-zero length; stored normalised)")
    spot_cutoff_deg: float | None = Field(None, gt=0.0, le=90.0, description="spot only: cone half-angle")
    spot_inner_deg: float | None = Field(None, ge=0.0, lt=90.0, description="spot only: half-angle of the inner "
                                         "cone, less than spot_cutoff_deg; used where the spot edge is smooth")
    spot_exponent: GLFloat = Field(0.0, ge=0.0, le=1e4)
    attenuation: tuple[
        Annotated[GLFloat, Field(ge=0.0)], Annotated[GLFloat, Field(ge=0.0)], Annotated[GLFloat, Field(ge=0.0)]
    ] = Field((1.0, 0.0, 0.0), description="(constant, linear, quadratic): 1 / (k0 + k1 d + k2 d^2)")

    @field_validator("to_light", "spot_direction")
    @classmethod
    def _normalised(cls, v: Vec3 | None) -> Vec3 | None:
        return _unit(v)

    @model_validator(mode="after")
    def _check(self) -> "Light":
        if self.type == "directional":
            if self.to_light is None:
                raise ValueError("a directional light needs 'to_light'")
            if self.position is not None:
                raise ValueError("a directional light has no 'position' (use 'to_light')")
            if self.attenuation != (1.0, 0.0, 0.0):
                raise ValueError("a directional light has no attenuation")
        else:
            if self.position is None:
                raise ValueError(f"a {self.type} light needs 'position'")
            if self.to_light is not None:
                raise ValueError(f"a {self.type} light has no 'to_light' (use 'position')")
            if not sum(self.attenuation) > 0:
                raise ValueError("attenuation factors must not all be zero")
        if self.type == "spot":
            if self.spot_direction is None or self.spot_cutoff_deg is None:
                raise ValueError("a spot light needs 'spot_direction' and 'spot_cutoff_deg'")
            if self.spot_inner_deg is not None and not self.spot_inner_deg < self.spot_cutoff_deg:
                raise ValueError(f"spot_inner_deg ({self.spot_inner_deg:g}) must be less than spot_cutoff_deg "
                                 f"({self.spot_cutoff_deg:g}): the inner cone lies inside the outer one")
        elif self.spot_direction is not None or self.spot_cutoff_deg is not None or self.spot_inner_deg is not None:
            raise ValueError(f"a {self.type} light has no spot parameters (use type = \"spot\")")
        return self

    @property
    def position_w(self) -> tuple[float, float, float, float]:
        """The lab framework's vec4 position: (to_light, 0) with a unit to_light, or (position, 1), world space."""
        if self.type == "directional":
            if self.to_light is None:  # _check requires it
                raise ValueError("a directional light needs 'to_light'")
            return (*self.to_light, 0.0)
        if self.position is None:  # _check requires it
            raise ValueError(f"a {self.type} light needs 'position'")
        return (*self.position, 1.0)

    @property
    def spot_cos_cutoff(self) -> float:
        """cos(cutoff half-angle); -1 for lights that are not spots (the lab framework's convention)."""
        if self.type != "spot":
            return -1.0
        if self.spot_cutoff_deg is None:  # _check requires it
            raise ValueError("a spot light needs 'spot_cutoff_deg'")
        return math.cos(math.radians(self.spot_cutoff_deg))

    @property
    def spot_cos_inner(self) -> float:
        """cos(inner cone half-angle) of a smooth spot edge; without an inner cone it is the outer cone's
        (a hard edge at the cutoff); -1 for lights that are not spots."""
        if self.type != "spot" or self.spot_inner_deg is None:
            return self.spot_cos_cutoff
        return math.cos(math.radians(self.spot_inner_deg))


class Scene(_Strict):
    name: str
    description: str = ""
    image: ImageSize = ImageSize()
    camera: Camera = Camera()
    model: ModelName = Field("phong/blinn-phong", description="default lighting model, SHADING[/SPECULAR]")
    global_ambient: Colour = (0.0, 0.0, 0.0)
    lights: list[Light] = Field(default_factory=list, max_length=8)
    objects: list[SceneObject] = Field(min_length=1)
    declared_effects: frozenset[Effect] | None = Field(None, alias="effects")
    textures: dict[str, TextureSpec] = Field(default_factory=dict, description="lighting maps by name")

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @model_validator(mode="after")
    def _maps_exist(self) -> "Scene":
        for k, obj in enumerate(self.objects):
            for kind, name in zip(MAP_KINDS, obj.material.maps, strict=True):
                if name is not None and name not in self.textures:
                    label = f" ({obj.name})" if obj.name else ""
                    known = ", ".join(sorted(self.textures)) or "none"
                    raise ValueError(f"objects[{k}]{label}.material.{kind}_map: no texture '{name}' in [textures] "
                                     f"(the scene's textures: {known})")
        return self

    @property
    def textured(self) -> bool:
        """Whether any object's material has a lighting map."""
        return any(name is not None for obj in self.objects for name in obj.material.maps)

    @property
    def default_model(self) -> LightingModel:
        return LightingModel.parse(self.model)

    @cached_property
    def effects(self) -> frozenset[Effect]:
        """The declared effects, or those the scene's contents call for.

        `positional` is never dropped by a declaration: it says what a light's position means.
        """
        if self.declared_effects is not None:
            return self.declared_effects | (derive_effects(self) & {Effect.POSITIONAL})
        return derive_effects(self)

    @property
    def aspect(self) -> float:
        return self.image.width / self.image.height


def _nonzero(*colours: Vec3) -> bool:
    return any(c > 0 for colour in colours for c in colour)


def derive_effects(scene: Scene) -> frozenset[Effect]:
    """Effects that change the image: a term is on when both a light (or global ambient) and a material have it."""
    mats = [o.material for o in scene.objects]
    lights = scene.lights
    out: set[Effect] = set()
    if _nonzero(scene.global_ambient, *(l.ambient for l in lights)) and _nonzero(*(m.ambient for m in mats)):
        out.add(Effect.AMBIENT)
    if _nonzero(*(l.diffuse for l in lights)) and _nonzero(*(m.diffuse for m in mats)):
        out.add(Effect.DIFFUSE)
    if _nonzero(*(l.specular for l in lights)) and _nonzero(*(m.specular for m in mats)):
        out.add(Effect.SPECULAR)
    if any(l.type != "directional" for l in lights):
        out.add(Effect.POSITIONAL)
    if any(l.type == "spot" for l in lights):
        out.add(Effect.SPOT)
    if any(l.type != "directional" and l.attenuation != (1.0, 0.0, 0.0) for l in lights):
        out.add(Effect.ATTENUATION)
    if len(lights) > 1:
        out.add(Effect.MULTIPLE_LIGHTS)
    return frozenset(out)


def active_light_count(scene: Scene) -> int:
    """How many lights the lighting sums over: all of them with `multiple_lights`, else at most the first."""
    return len(scene.lights) if Effect.MULTIPLE_LIGHTS in scene.effects else min(1, len(scene.lights))


# --- loading -----------------------------------------------------------------------------------------------

def parse_scene(data: dict, *, source: str = "<scene>") -> Scene:
    """Validate a decoded scene table; raises SceneError naming the source, the field and the problem."""
    try:
        return Scene.model_validate(data)
    except ValidationError as err:
        problems = field_messages(err)
        field, msg = problems[0]
        more = "" if len(problems) == 1 else "; also " + "; ".join(f"{f}: {m}" for f, m in problems[1:4])
        raise SceneError(msg + more, file=source, field=field) from None


def load_scene(path: str | Path) -> Scene:
    """Load a scene from a TOML file."""
    path = Path(path)
    data = read_toml(path, SceneError, "scene")
    data.setdefault("name", path.stem)
    textures = data.get("textures")
    if isinstance(textures, dict):  # PNGs live beside the scene file
        for spec in textures.values():
            if isinstance(spec, dict) and isinstance(spec.get("file"), str):
                spec["file"] = str((path.parent / spec["file"]).resolve())
    return parse_scene(data, source=str(path))


def builtin_scene_paths() -> dict[str, Path]:
    """Built-in scenes by name: `scenes/NAME.toml` and `scenes/hard/NAME.toml` as `hard/NAME`."""
    out = {p.stem: p for p in sorted(SCENES_DIR.glob("*.toml"))}
    out.update({f"hard/{p.stem}": p for p in sorted((SCENES_DIR / "hard").glob("*.toml"))})
    return out


def resolve_scene(name_or_path: str | Path) -> Scene:
    """A built-in scene by name, or a scene file by path."""
    return load_scene(builtin_or_file(name_or_path, builtin_scene_paths(), "scene", SceneError))
