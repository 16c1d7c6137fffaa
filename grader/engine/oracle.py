"""The float64 oracle: the lecture's lighting equations in numpy, independent of the reference GLSL.

What the GPU does here is rasterisation and interpolation only; every lighting equation is evaluated in
numpy float64 by :func:`shade`, written from the specification (issue 2, "Reference shaders"):

- L = normalize(light.position.xyz - P * light.position.w) (w = 0: directional, xyz points to the light),
  V = normalize(eye - P) (local viewer);
- diffuse = max(N.L, 0);
- Phong: R = -L + 2 (N.L) N, factor = max(R.V, 0)^s; Blinn-Phong: H = normalize(L + V),
  factor = max(N.H, 0)^s; the specular term is 0 wherever N.L <= 0;
- spot (`spot` lights, with Effect.SPOT): c = dot(-L, normalize(spot_direction)),
  c > cos(cutoff) ? c^exponent : 0, scaling diffuse and specular;
- attenuation (point and spot, with Effect.ATTENUATION): 1 / (k0 + k1 d + k2 d^2), scaling ambient,
  diffuse and specular;
- colour = Ma (global_ambient + sum light ambient) + Md sum diffuse + Ms sum specular, clamped to [0, 1];
  only the terms in `scene.effects` are computed, over the first `active_light_count(scene)` lights;
- lighting maps (textured scenes): Ma, Md and Ms are multiplied by the material's maps at the point's texture
  coordinates (grader.engine.textures: bilinear, repeating; per-vertex shading samples them at the vertices).

Under the model's lighting conventions (grader/spec/conventions.py; the above are the lecture's):

- specular_gating "none": the specular term also where N.L <= 0;
- spot_edge "smooth": clamp((c - cos(outer)) / (cos(inner) - cos(outer)), 0, 1) c^exponent (no inner cone:
  the hard edge at the cutoff);
- renormalize "fragment": per-fragment shading interpolates normalize-free model_it @ n (normalised per pixel);
- two_sided: back faces (as the rasteriser decides them, gl_FrontFacing) are lit with -N.

Where the maths is undefined the oracle defines it as the reference does: normalize(0) = 0 (a zero normal
gets ambient only), x^0 = 1 where lit (also for x = 0), x^s = 0 for x <= 0 and s > 0, and the attenuation
denominator is floored at 1e-30. Vectors are normalised in a stable form (divided by their largest
component first), so neither huge nor tiny vectors overflow or underflow.

Three ways to get an image:

- :func:`render`: the scene's meshes, any lighting model. Phong shading: a G-buffer pass
  (grader/glsl/oracle_gbuffer.*) interpolates world position and normal, computed per vertex in float64
  and fed as attributes, and numpy shades each pixel. Flat and Gouraud: numpy shades each vertex and
  grader/glsl/oracle_colour.* interpolates the colours (or, flat, lets GL pick the provoking vertex's).
- :func:`raycast_spheres`: analytic ground truth for scenes made of spheres only, no tessellation.
- :func:`shade` on its own, for any points and normals.

Each image comes with `undecided` pixels: those whose value hinges on a comparison that float32 (the GPU)
and float64 (the oracle) may decide differently. See :func:`render`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grader.engine.geometry import ObjectGeometry, object_geometry
from grader.engine.render import Renderer, scene_matrices, set_uniform
from grader.engine.shaders import INTERNAL_DIR
from grader.engine.textures import sample, texels
from grader.spec.scene import (
    Effect,
    LightingModel,
    Material,
    Scene,
    SceneObject,
    Shading,
    SpecularModel,
    active_light_count,
)

#: A comparison a > b is "near" its threshold when |a - b| < NEAR * scale, where `scale` is the size its
#: float32 rounding error is proportional to (see _lighting): ~1 for ordinary geometry, so "within 1e-5";
#: 0 only when every term is exactly 0 (e.g. N.L for a plane grazed by an axis-aligned light, or a spot
#: cosine of exactly 0 against a 90 degree cutoff), which float32 reproduces exactly. float32 rounding of
#: these values is ~1e-7, so the band is ~100 times wider than needed.
NEAR = 1e-5
#: A pixel is undecided when flipping its near comparisons changes its colour by more than this.
CHANGE = 1e-5

_ATTENUATION_FLOOR = 1e-30


@dataclass(frozen=True)
class OracleFrame:
    """`colour` (H, W, 3) float64, `coverage` and `undecided` (H, W) bool; row 0 at the top."""

    colour: np.ndarray
    coverage: np.ndarray
    undecided: np.ndarray


# --- numerics ----------------------------------------------------------------------------------------------

def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the rows of `v` (..., 3), float64; zero (and non-finite) rows map to zero.

    Stable: each row is divided by its largest absolute component before squaring, so |v| ~ 1e±200 works.
    """
    v = np.asarray(v, dtype=np.float64)
    m = np.max(np.abs(v), axis=-1, keepdims=True)
    ok = (m > 0) & np.isfinite(m)
    s = np.divide(v, m, out=np.zeros_like(v), where=ok)
    n = np.sqrt(np.sum(s * s, axis=-1, keepdims=True))  # in [1, sqrt(3)] where ok
    return np.divide(s, n, out=np.zeros_like(v), where=ok)


def length(v: np.ndarray) -> np.ndarray:
    """|v| along the last axis (...,), stable like :func:`normalize`; 0 for zero rows."""
    v = np.asarray(v, dtype=np.float64)
    m = np.max(np.abs(v), axis=-1, keepdims=True)
    ok = m > 0
    s = np.divide(v, m, out=np.zeros_like(v), where=ok)
    return (m * np.sqrt(np.sum(s * s, axis=-1, keepdims=True)))[..., 0]


def power(x: np.ndarray, s: float) -> np.ndarray:
    """x^s with the reference's definitions: 1 for s = 0 (any x), 0 for x <= 0 and s > 0."""
    x = np.asarray(x, dtype=np.float64)
    if not s > 0:
        return np.ones_like(x)
    out = np.zeros_like(x)
    pos = x > 0
    out[pos] = x[pos] ** s
    return out


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


# --- lighting ----------------------------------------------------------------------------------------------

Maps = tuple[np.ndarray, np.ndarray, np.ndarray]
"""Per-point multipliers (N, 3) of a material's ambient, diffuse and specular colours: its lighting maps."""


def material_maps(scene: Scene, material: Material, uv: np.ndarray) -> Maps | None:
    """The material's lighting maps sampled at texture coordinates `uv` (N, 2), or None if it has none."""
    if not any(name is not None for name in material.maps):
        return None
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    a, d, s = (np.ones((uv.shape[0], 3)) if name is None else sample(texels(scene.textures[name]), uv)
               for name in material.maps)
    return a, d, s


def _lighting(scene: Scene, model: LightingModel, P: np.ndarray, N: np.ndarray, material: Material,
              flip: tuple[str, int] | None = None, near: float = NEAR, maps: Maps | None = None
              ) -> tuple[np.ndarray, list[tuple[str, int, np.ndarray]]]:
    """Colours (N, 3) and the comparisons near their thresholds, as (kind, light index, mask). `maps`: the
    material's lighting maps at each point (None: none).

    `flip = (kind, i)` inverts comparison `kind` ("spot": c > cos(cutoff); "lit": N.L > 0 for the specular
    term) of light i at every point: the value the other side of the threshold would give.
    """
    effects = scene.effects
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    N = np.asarray(N, dtype=np.float64).reshape(-1, 3)
    n = P.shape[0]
    eye = np.asarray(scene.camera.eye, dtype=np.float64)
    V = normalize(eye - P)

    ambient = np.broadcast_to(np.asarray(scene.global_ambient, np.float64), (n, 3)).copy()
    diffuse = np.zeros((n, 3))
    specular = np.zeros((n, 3))
    close: list[tuple[str, int, np.ndarray]] = []
    shininess = float(material.shininess)
    gated = model.conventions.specular_gating == "n_dot_l"
    smooth_spot = model.conventions.spot_edge == "smooth"

    for i, light in enumerate(scene.lights[: active_light_count(scene)]):
        position = np.asarray(light.position_w, dtype=np.float64)
        to_light = position[:3] - P * position[3]
        L = normalize(to_light)
        # The rounding scale of each component of L: to_light_i = pos_i - P_i w is off by
        # ~eps (|pos_i| + |P_i w|), relative to |to_light| (this bounds |L_i| from above). A component that
        # is exactly 0 with exact inputs (a vertex in the plane of an axis-aligned light) stays exactly 0 in
        # float32 too. Dot products with L are then off by ~eps * sum_i |X_i| * l_scale_i.
        with np.errstate(divide="ignore", invalid="ignore"):
            l_scale = (np.abs(position[:3]) + np.abs(P * position[3])) / length(to_light)[:, None]
        l_scale = np.where(np.isfinite(l_scale), l_scale, np.inf)

        factor = np.ones(n)
        if Effect.ATTENUATION in effects and light.type != "directional":
            k0, k1, k2 = light.attenuation
            d = length(to_light)
            factor = 1.0 / np.maximum(k0 + k1 * d + k2 * d * d, _ATTENUATION_FLOOR)
        ambient += factor[:, None] * np.asarray(light.ambient, np.float64)

        if Effect.SPOT in effects and light.type == "spot" and smooth_spot and \
                light.spot_cos_inner > light.spot_cos_cutoff:
            axis = normalize(np.asarray(light.spot_direction, np.float64))
            c = _dot(-L, axis)
            # continuous in c: no comparison float32 could decide otherwise
            edge = np.clip((c - light.spot_cos_cutoff) / (light.spot_cos_inner - light.spot_cos_cutoff), 0.0, 1.0)
            factor = factor * edge * power(c, light.spot_exponent)
        elif Effect.SPOT in effects and light.type == "spot":
            axis = normalize(np.asarray(light.spot_direction, np.float64))
            c = _dot(-L, axis)
            cos_cutoff = light.spot_cos_cutoff
            inside = c > cos_cutoff
            # rounding scale of c and of cos(cutoff); ~1 unless every term of c is (exactly) tiny
            scale = _dot(np.abs(axis), l_scale) + abs(cos_cutoff)
            close.append(("spot", i, np.abs(c - cos_cutoff) < near * scale))
            if flip == ("spot", i):
                inside = ~inside
            factor = factor * np.where(inside, power(c, light.spot_exponent), 0.0)

        n_dot_l = _dot(N, L)
        diffuse += (factor * np.maximum(n_dot_l, 0.0))[:, None] * np.asarray(light.diffuse, np.float64)

        if Effect.SPECULAR in effects and not gated:
            lit = np.ones(n, bool)
        elif Effect.SPECULAR in effects:
            lit = n_dot_l > 0.0
            # rounding of N.L is relative to the size of its terms: N.L = 0 with every term exactly 0
            # (a normal perpendicular to an axis-aligned light) is decided in float32 too
            close.append(("lit", i, np.abs(n_dot_l) < near * _dot(np.abs(N), l_scale)))
            if flip == ("lit", i):
                lit = ~lit
        if Effect.SPECULAR in effects:
            if model.specular is SpecularModel.PHONG:
                R = -L + 2.0 * n_dot_l[:, None] * N
                cos_beta = _dot(R, V)
            else:
                H = normalize(L + V)
                cos_beta = _dot(N, H)
            s = np.where(lit, factor * power(np.maximum(cos_beta, 0.0), shininess), 0.0)
            specular += s[:, None] * np.asarray(light.specular, np.float64)

    colour = np.zeros((n, 3))
    ma, md, ms = (np.asarray(c, np.float64) for c in (material.ambient, material.diffuse, material.specular))
    if maps is not None:  # lighting maps: per-point reflectances
        ma, md, ms = ma * maps[0], md * maps[1], ms * maps[2]
    if Effect.AMBIENT in effects:
        colour += ma * ambient
    if Effect.DIFFUSE in effects:
        colour += md * diffuse
    if Effect.SPECULAR in effects:
        colour += ms * specular
    return np.clip(colour, 0.0, 1.0), close


def shade(scene: Scene, model: LightingModel | None, P_world: np.ndarray, N_world: np.ndarray,
          material: Material, uv: np.ndarray | None = None) -> np.ndarray:
    """Lit colour (N, 3) float64 in [0, 1] of world-space points `P_world` (N, 3) with unit (or zero)
    world-space normals `N_world` (N, 3), for `material` under the scene's lights and effects; `uv` (N, 2): the
    points' texture coordinates, for the material's lighting maps."""
    maps = None if uv is None else material_maps(scene, material, uv)
    return _lighting(scene, model or scene.default_model, P_world, N_world, material, maps=maps)[0]


def shade_with_margin(scene: Scene, model: LightingModel | None, P_world: np.ndarray, N_world: np.ndarray,
                      material: Material, *, near: float = NEAR, uv: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Colours (N, 3) as :func:`shade`, and (N,) how much each could change if its comparisons that lie
    within `near` of their threshold went the other way: the sum over those comparisons of the max-channel
    change that flipping it alone causes (0 where no comparison is near)."""
    model = model or scene.default_model
    maps = None if uv is None else material_maps(scene, material, uv)
    colour, close = _lighting(scene, model, P_world, N_world, material, near=near, maps=maps)
    amount = np.zeros(colour.shape[0])
    P = np.asarray(P_world, np.float64).reshape(-1, 3)
    N = np.asarray(N_world, np.float64).reshape(-1, 3)
    for kind, i, mask in close:
        if mask.any():
            sub = None if maps is None else (maps[0][mask], maps[1][mask], maps[2][mask])
            alt, _ = _lighting(scene, model, P[mask], N[mask], material, flip=(kind, i), maps=sub)
            amount[mask] += np.abs(alt - colour[mask]).max(axis=1)
    return colour, amount


# --- rendering through the rasteriser ----------------------------------------------------------------------

def _world_vertices(geometry: ObjectGeometry, unit: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """World positions (model @ p) and world normals (normalize(model_it @ n); not normalised when `unit` is
    False: renormalize = "fragment"), float64."""
    p = geometry.mesh.positions.astype(np.float64)
    n = geometry.mesh.normals.astype(np.float64)
    P = p @ geometry.model[:3, :3].T + geometry.model[:3, 3]
    N = n @ geometry.model_it.T
    return P, normalize(N) if unit else N


def _per_object(scene: Scene, arrays: list[list[np.ndarray]], names: list[tuple[str, str]]):
    """An `extra_buffers` callback for Renderer.draw_objects that feeds object k its arrays (float32)."""
    keys = [object_geometry(obj).key for obj in scene.objects]
    state = {"k": 0}

    def extra(renderer: Renderer, geometry: ObjectGeometry):
        k = state["k"]
        state["k"] += 1
        assert geometry.key == keys[k], "draw_objects drew the objects out of scene order"
        return [(renderer.ctx.buffer(np.ascontiguousarray(a, dtype=np.float32).tobytes()), fmt, name)
                for a, (fmt, name) in zip(arrays[k], names, strict=True)]

    return extra


def _bind_object_index(scene: Scene):
    index = {id(obj): k for k, obj in enumerate(scene.objects)}

    def bind(program, obj: SceneObject, geometry: ObjectGeometry) -> None:
        set_uniform(program, "u_object", float(index[id(obj)]))

    return bind


def render(renderer: Renderer, scene: Scene, model: LightingModel | None = None, *,
           size: tuple[int, int] | None = None) -> OracleFrame:
    """The oracle image of `scene` with lighting `model` (default: the scene's), at `size` (default: the
    scene's image size), rasterised by GL, lit by :func:`shade`.

    Phong shading: a float32 G-buffer holds each pixel's interpolated world position and normal (per-vertex
    values computed in float64: model @ p and normalize(model_it @ n)); numpy renormalises the normal and
    shades every covered pixel in float64.

    Flat and Gouraud: numpy shades every vertex (world position, renormalised world normal) in float64; GL
    interpolates those colours, or with `flat` interpolation takes the provoking vertex's (GL's default:
    the last vertex of each triangle), exactly the per-vertex/pixel relation of the reference.

    `undecided` marks pixels whose colour depends on a comparison that float32 and float64 rounding can
    decide differently: the spot test c > cos(cutoff), or, where a specular term switches on or off, the
    guard N.L > 0, when its two sides are within NEAR (1e-5) times the scale of their rounding error (see
    NEAR: ~1 normally; 0 when every term is exactly 0, as for a plane grazed by an axis-aligned light,
    which float32 decides exactly as float64 does).

    Phong shading: pixels where such a comparison is near and flipping it changes the colour by more than
    CHANGE. Flat and Gouraud: the alternative is rendered alongside the colours — every vertex with a
    near comparison is forced to the other side, and the per-vertex difference |alternative - colour|
    (max channel, summed over its near comparisons, each flipped alone) is interpolated (Gouraud) or taken
    from the provoking vertex (flat) like the colour itself; pixels where it exceeds CHANGE are undecided.
    Carrying the difference rather than the alternative colour keeps flips at several vertices of one
    triangle from cancelling; pixels of triangles whose flip changes nothing stay decided.
    """
    model = model or scene.default_model
    size = size or (scene.image.width, scene.image.height)
    w, h = size
    view_projection = scene_matrices(scene, size)["view_projection"]
    geometries = [object_geometry(obj) for obj in scene.objects]
    two_sided = model.conventions.two_sided
    vertices = [_world_vertices(g, unit=not (model.shading is Shading.PHONG
                                             and model.conventions.renormalize == "fragment"))
                for g in geometries]

    textured = scene.textured
    if model.shading is Shading.PHONG:
        program = renderer.programs.get(INTERNAL_DIR / "oracle_gbuffer.vert", INTERNAL_DIR / "oracle_gbuffer.frag",
                                        {"ORACLE_TEXCOORD": ""} if textured else {})
        arrays = [list(v) + ([g.mesh.texcoords] if textured else []) for v, g in zip(vertices, geometries,
                                                                                     strict=True)]
        names = [("3f", "world_position"), ("3f", "world_normal")] + ([("2f", "world_texcoord")] if textured else [])
        extra = _per_object(scene, arrays, names)
        set_uniform(program, "u_view_projection", view_projection)
        with renderer.target(size, outputs=3 if textured else 2) as read:
            renderer.draw_objects(scene, program, _bind_object_index(scene),
                                  extra_buffers=lambda g: extra(renderer, g))
            (gpos, gnormal, *gtex), coverage = read()
        colour = np.zeros((h, w, 3))
        undecided = np.zeros((h, w), bool)
        object_index = np.rint(gpos[..., 3]).astype(np.int64)
        for k, obj in enumerate(scene.objects):
            sel = coverage & (object_index == k)
            if not sel.any():
                continue
            P = gpos[sel][:, :3].astype(np.float64)
            N = normalize(gnormal[sel][:, :3].astype(np.float64))
            uv = gtex[0][sel][:, :2].astype(np.float64) if textured else None
            if two_sided:  # the G-buffer's normal.w is gl_FrontFacing
                N = np.where(gnormal[sel][:, 3:4] > 0.5, N, -N)
            c, amount = shade_with_margin(scene, model, P, N, obj.material, uv=uv)
            colour[sel] = c
            undecided[sel] = amount > CHANGE
        return OracleFrame(colour, coverage, undecided)

    data = []
    for obj, (P, N), g in zip(scene.objects, vertices, geometries, strict=True):
        uv = g.mesh.texcoords if textured else None  # per-vertex lighting: the maps at the vertices
        c, amount = shade_with_margin(scene, model, P, N, obj.material, uv=uv)
        data.append([P, np.concatenate([c, amount[:, None]], axis=1)])
        if two_sided:  # the back face's colour, lit with -N; the fragment stage picks by gl_FrontFacing
            c, amount = shade_with_margin(scene, model, P, -N, obj.material, uv=uv)
            data[-1].append(np.concatenate([c, amount[:, None]], axis=1))
    defines = {"ORACLE_FLAT": ""} if model.shading is Shading.FLAT else {}
    names = [("3f", "world_position"), ("4f", "vertex_data")]
    if two_sided:
        defines["ORACLE_TWO_SIDED"] = ""
        names.append(("4f", "vertex_back"))
    program = renderer.programs.get(INTERNAL_DIR / "oracle_colour.vert", INTERNAL_DIR / "oracle_colour.frag",
                                    defines)
    extra = _per_object(scene, data, names)
    set_uniform(program, "u_view_projection", view_projection)
    with renderer.target(size, outputs=1) as read:
        renderer.draw_objects(scene, program, lambda *_: None, extra_buffers=lambda g: extra(renderer, g))
        (out,), coverage = read()
    # the exact interpolation of colours in [0, 1] is in [0, 1]; llvmpipe's float32 attribute plane
    # equations overshoot by up to ~1e-4 where colours change fast (measured: 1.000109, specular-torus)
    colour = np.where(coverage[..., None], np.clip(out[..., :3].astype(np.float64), 0.0, 1.0), 0.0)
    undecided = coverage & (out[..., 3] > CHANGE)
    return OracleFrame(colour, coverage, undecided)


# --- analytic spheres --------------------------------------------------------------------------------------

def raycast_spheres(scene: Scene, model: LightingModel | None = None, *,
                    size: tuple[int, int] | None = None, near: float = NEAR, grazing: float = 0.0
                    ) -> OracleFrame:
    """Analytic per-pixel (Phong-shaded) image of a scene whose objects are all smooth spheres.

    One ray per pixel centre, from the near plane to the far plane of the camera of `scene_matrices`
    (so the near/far clipping matches the rasteriser's); each sphere is the unit sphere in object space
    under any affine model matrix: the ray is intersected in object space, the nearest hit in [near, far]
    wins, the world normal is normalize(model_it @ p_object) and the pixel is lit by :func:`shade`.
    `undecided` as in :func:`render` (Phong shading), with `near` in place of NEAR: comparing against a
    tessellated sphere, whose normals and positions are off by far more than rounding, needs a wider band
    around the discontinuities (the terminator with a specular term, the spot's edge); and `grazing`:
    pixels where the surface is seen at N.V < `grazing`, and their 8 neighbours, are undecided too (near a
    silhouette a tessellated surface's sag moves the hit point along the surface by sag * tan(view angle),
    and the silhouette of an occluder moves over what lies behind it). The lighting
    model's shading frequency is ignored (the ground truth is per pixel); its specular model is used.

    Raises ValueError if an object is not a sphere with smooth normals (a faceted sphere is not a sphere).
    """
    for obj in scene.objects:
        if obj.mesh.kind != "sphere" or obj.mesh.normals != "smooth":
            what = obj.mesh.kind if obj.mesh.kind != "sphere" else "faceted sphere"
            raise ValueError(f"raycast_spheres: scene '{scene.name}' has a {what} object "
                             f"({obj.name or 'unnamed'}); only smooth spheres have an analytic form")
    model = model or scene.default_model
    w, h = size or (scene.image.width, scene.image.height)
    inv_vp = np.linalg.inv(scene_matrices(scene, (w, h))["view_projection"])

    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    ndc_x = (2.0 * (xs + 0.5) / w - 1.0).ravel()
    ndc_y = (1.0 - 2.0 * (ys + 0.5) / h).ravel()

    def unproject(z: float) -> np.ndarray:
        clip = np.stack([ndc_x, ndc_y, np.full_like(ndc_x, z), np.ones_like(ndc_x)], axis=1)
        world = clip @ inv_vp.T
        return world[:, :3] / world[:, 3:4]

    origin = unproject(-1.0)  # on the near plane
    direction = unproject(1.0) - origin  # to the far plane: t in [0, 1] spans the view volume

    best_t = np.full(origin.shape[0], np.inf)
    best_k = np.full(origin.shape[0], -1)
    hits = []
    for k, obj in enumerate(scene.objects):
        g = object_geometry(obj)
        inv_model = np.linalg.inv(g.model)
        o = origin @ inv_model[:3, :3].T + inv_model[:3, 3]
        d = direction @ inv_model[:3, :3].T
        a = _dot(d, d)
        b = 2.0 * _dot(o, d)
        c = _dot(o, o) - 1.0
        disc = b * b - 4.0 * a * c
        hit = disc >= 0
        root = np.sqrt(np.where(hit, disc, 0.0))
        q = -0.5 * (b + np.copysign(root, b))  # stable roots: q / a and c / q
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = q / a, np.where(q != 0, c / q, np.inf)
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        t = np.where((lo >= 0) & (lo <= 1), lo, np.where((hi >= 0) & (hi <= 1), hi, np.inf))
        t = np.where(hit, t, np.inf)
        closer = t < best_t
        best_t[closer], best_k[closer] = t[closer], k
        hits.append((o, d, g))

    colour = np.zeros((h * w, 3))
    undecided = np.zeros(h * w, bool)
    graze = np.zeros(h * w, bool)
    eye = np.asarray(scene.camera.eye, np.float64)
    for k, obj in enumerate(scene.objects):
        sel = best_k == k
        if not sel.any():
            continue
        o, d, g = hits[k]
        t = best_t[sel][:, None]
        p_object = o[sel] + t * d[sel]
        P = origin[sel] + t * direction[sel]
        N = normalize(normalize(p_object) @ g.model_it.T)
        if model.conventions.two_sided:  # a back face as GL decides it: seen from inside, mirrored by det < 0
            back = (_dot(N, direction[sel]) > 0) != (np.linalg.det(g.model[:3, :3]) < 0)
            N = np.where(back[:, None], -N, N)
        unit = normalize(p_object)  # the sphere's texture coordinates (grader.engine.meshes.sphere), exactly
        uv = np.stack([np.mod(np.arctan2(-unit[:, 2], unit[:, 0]), 2 * np.pi) / (2 * np.pi),
                       1.0 - np.arccos(np.clip(unit[:, 1], -1.0, 1.0)) / np.pi], -1)
        c, amount = shade_with_margin(scene, model, P, N, obj.material, near=near, uv=uv)
        colour[sel] = c
        undecided[sel] = amount > CHANGE
        graze[sel] = _dot(N, normalize(eye - P)) < grazing
    coverage = (best_k >= 0).reshape(h, w)
    undecided = undecided.reshape(h, w) | (_dilate(graze.reshape(h, w)) & coverage)
    return OracleFrame(colour.reshape(h, w, 3), coverage, undecided)


# --- the pixel probe ---------------------------------------------------------------------------------------

def _vec(v: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(v, np.float64).ravel()]


def point_quantities(scene: Scene, model: LightingModel | None, P_world, N_world, material: Material) -> dict:
    """The lighting of one surface point, step by step as the lecture writes it (the same rules as :func:`shade`):
    V, per light L, N.L, attenuation, the spot factor, R or H, cos(beta), the specular factor and each term's
    colour contribution; `colour` is :func:`shade`'s value at the point (clamped) and `unclamped` the terms' sum.
    """
    model = model or scene.default_model
    effects = scene.effects
    P = np.asarray(P_world, np.float64).reshape(3)
    N = np.asarray(N_world, np.float64).reshape(3)
    eye = np.asarray(scene.camera.eye, np.float64)
    V = normalize(eye - P)
    smooth_spot = model.conventions.spot_edge == "smooth"
    ma, md, ms = (np.asarray(c, np.float64) for c in (material.ambient, material.diffuse, material.specular))
    ambient_light = np.asarray(scene.global_ambient, np.float64).copy()
    lights = []
    total_diffuse = np.zeros(3)
    total_specular = np.zeros(3)
    for i, light in enumerate(scene.lights[: active_light_count(scene)]):
        position = np.asarray(light.position_w, np.float64)
        to_light = position[:3] - P * position[3]
        L = normalize(to_light)
        entry: dict = {"index": i, "type": light.type, "L": _vec(L)}
        attenuation = 1.0
        if Effect.ATTENUATION in effects and light.type != "directional":
            k0, k1, k2 = light.attenuation
            d = float(length(to_light))
            attenuation = 1.0 / max(k0 + k1 * d + k2 * d * d, _ATTENUATION_FLOOR)
            entry["distance"] = d
        entry["attenuation"] = attenuation
        ambient_light += attenuation * np.asarray(light.ambient, np.float64)
        spot = 1.0
        if Effect.SPOT in effects and light.type == "spot":
            c = float(_dot(-L, normalize(np.asarray(light.spot_direction, np.float64))))
            inside = c > light.spot_cos_cutoff
            if smooth_spot and light.spot_cos_inner > light.spot_cos_cutoff:  # the smooth edge (as :func:`shade`)
                edge = min(max((c - light.spot_cos_cutoff) / (light.spot_cos_inner - light.spot_cos_cutoff), 0.0), 1.0)
                spot = edge * float(power(np.array(c), light.spot_exponent))
                entry.update(spot_cos_inner=light.spot_cos_inner, spot_edge=edge)
            else:
                spot = float(power(np.array(c), light.spot_exponent)) if inside else 0.0
            entry.update(spot_cos=c, spot_cos_cutoff=light.spot_cos_cutoff, inside_cone=bool(inside))
        entry["spot_factor"] = spot
        factor = attenuation * spot
        n_dot_l = float(_dot(N, L))
        entry["N_dot_L"] = n_dot_l
        diffuse = factor * max(n_dot_l, 0.0) * np.asarray(light.diffuse, np.float64)
        if Effect.DIFFUSE in effects:
            entry["diffuse"] = _vec(md * diffuse)
            total_diffuse += diffuse
        if Effect.SPECULAR in effects:
            if model.specular is SpecularModel.PHONG:
                R = -L + 2.0 * n_dot_l * N
                cos_beta = float(_dot(R, V))
                entry["R"] = _vec(R)
            else:
                H = normalize(L + V)
                cos_beta = float(_dot(N, H))
                entry["H"] = _vec(H)
            gated = n_dot_l > 0.0 or model.conventions.specular_gating == "none"
            s_factor = float(power(np.array(max(cos_beta, 0.0)), float(material.shininess))) if gated else 0.0
            entry.update(cos_beta=cos_beta, lit=bool(gated), specular_factor=s_factor)
            specular = factor * s_factor * np.asarray(light.specular, np.float64)
            entry["specular"] = _vec(ms * specular)
            total_specular += specular
        lights.append(entry)
    unclamped = np.zeros(3)
    terms: dict[str, list[float]] = {}
    if Effect.AMBIENT in effects:
        terms["ambient"] = _vec(ma * ambient_light)
        unclamped += ma * ambient_light
    if Effect.DIFFUSE in effects:
        unclamped += md * total_diffuse
    if Effect.SPECULAR in effects:
        unclamped += ms * total_specular
    return {"P": _vec(P), "N": _vec(N), "V": _vec(V), "lights": lights, "terms": terms,
            "unclamped": _vec(unclamped), "colour": _vec(shade(scene, model, P[None], N[None], material)[0])}


def _pixel_ray(scene: Scene, size: tuple[int, int], x: int, y: int) -> tuple[np.ndarray, np.ndarray]:
    """World-space ray through the centre of pixel (x, y) (row 0 at the top) from the near to the far plane
    (t in [0, 1] spans the view volume), as :func:`raycast_spheres` casts them."""
    w, h = size
    inv_vp = np.linalg.inv(scene_matrices(scene, (w, h))["view_projection"])
    ndc = np.array([2.0 * (x + 0.5) / w - 1.0, 1.0 - 2.0 * (y + 0.5) / h])

    def unproject(z: float) -> np.ndarray:
        world = inv_vp @ np.array([ndc[0], ndc[1], z, 1.0])
        return world[:3] / world[3]

    origin = unproject(-1.0)
    return origin, unproject(1.0) - origin


def probe(scene: Scene, model: LightingModel | None, x: int, y: int, *, size: tuple[int, int] | None = None
          ) -> dict | None:
    """What the oracle knows about pixel (x, y) (row 0 at the top) of `scene` at `size` (default: its image size):
    the surface point under the pixel's centre and its lighting (:func:`point_quantities`), or None where no
    object covers the centre.

    The surface point is the nearest hit of the ray through the pixel centre with the scene's triangles (the
    meshes the rasteriser draws), position and normal interpolated with the hit's barycentric coordinates --
    the perspective-correct interpolation of the G-buffer pass of :func:`render`, computed in float64 without
    GL. Phong shading lights that point; flat shading lights the triangle's provoking (last) vertex, Gouraud
    shading the three vertices, and `colour` is then their interpolation (`vertex_colours` lists them).
    Keys besides point_quantities': `object` (index), `object_name`, `triangle`, `barycentric`, `shading`.
    """
    model = model or scene.default_model
    w, h = size or (scene.image.width, scene.image.height)
    if not (0 <= x < w and 0 <= y < h):
        raise ValueError(f"pixel ({x}, {y}) is outside the {w}x{h} image")
    origin, direction = _pixel_ray(scene, (w, h), x, y)
    best: tuple[float, int, int, float, float] | None = None
    for k, obj in enumerate(scene.objects):
        P, _N = _world_vertices(object_geometry(obj))
        tri = object_geometry(obj).mesh.indices.reshape(-1, 3)
        a, b, c = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
        e1, e2 = b - a, c - a
        pvec = np.cross(direction, e2)
        det = _dot(e1, pvec)
        ok = np.abs(det) > 1e-300
        inv = np.divide(1.0, det, out=np.zeros_like(det), where=ok)
        tvec = origin - a
        u = _dot(tvec, pvec) * inv
        qvec = np.cross(tvec, e1)
        v = _dot(np.broadcast_to(direction, qvec.shape), qvec) * inv
        t = _dot(e2, qvec) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)
        if hit.any():
            j = int(np.argmin(np.where(hit, t, np.inf)))
            if best is None or t[j] < best[0]:
                best = (float(t[j]), k, j, float(u[j]), float(v[j]))
    if best is None:
        return None
    _t, k, j, u, v = best
    obj = scene.objects[k]
    geometry = object_geometry(obj)
    P, N = _world_vertices(geometry)
    corners = geometry.mesh.indices.reshape(-1, 3)[j]
    weights = np.array([1.0 - u - v, u, v])
    point = weights @ P[corners]
    normal = normalize(weights @ N[corners])
    a, b, c = P[corners]
    back = float(_dot(np.cross(b - a, c - a), np.asarray(scene.camera.eye, np.float64) - a)) < 0.0
    if model.conventions.two_sided and back:  # two-sided lighting: a back face is lit with the flipped normal
        normal = -normal
        N = -N
    if model.shading is Shading.FLAT:
        out = point_quantities(scene, model, P[corners[2]], N[corners[2]], obj.material)
    else:
        out = point_quantities(scene, model, point, normal, obj.material)
    if model.shading is Shading.GOURAUD:
        colours = shade(scene, model, P[corners], N[corners], obj.material)
        out["vertex_colours"] = [_vec(c) for c in colours]
        out["colour"] = _vec(np.clip(weights @ colours, 0.0, 1.0))
    out.update(object=k, object_name=obj.name, triangle=j, barycentric=_vec(weights), shading=model.shading.value,
               specular_model=model.specular.value, pixel=[x, y])
    return out


def _dilate(mask: np.ndarray) -> np.ndarray:
    """`mask` grown by one pixel (3x3)."""
    p = np.pad(mask, 1)
    h, w = mask.shape
    return np.logical_or.reduce([p[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)])


__all__ = ["OracleFrame", "shade", "shade_with_margin", "render", "raycast_spheres", "normalize", "length",
           "power", "probe", "point_quantities", "material_maps", "NEAR", "CHANGE"]
