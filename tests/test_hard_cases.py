"""Hard cases stay numerically stable (issue 2): the scenes under scenes/hard/.

For every hard scene and every lighting model that applies to it:

- `test_finite_and_in_range`: no NaN or Inf anywhere in the float framebuffer, every value in [0, 1];
- `test_behaviour`: the scene's own check of the behaviour it stresses (`CHECKS`, one per scene; a hard
  scene without one fails `test_every_hard_scene_has_a_check`). Most checks compare against a "twin" scene
  that must give the same image by construction (the scene at unit scale, the far point light as a
  directional one, unit normals instead of 1e30 ones, ...) or against exact values (ambient only).

Agreement with the float64 oracle is tests/test_reference.py's job. Where a naive formula breaks,
`test_naive_form_fails` renders the scene with a naive copy of the reference shaders (tests/_naive.py) and
shows it failing these same checks on this machine's GL, while the reference passes them.

Documented behaviour where the maths is undefined or knife-edge:
- a zero normal (degenerate-mesh) shades as N = 0: ambient only, at vertices (flat, Gouraud) and wherever
  the interpolated normal is exactly 0 (Phong shading);
- shininess 0 gives a specular factor of 1 wherever N.L > 0, also where cos_beta <= 0 (pow(0, 0) := 1);
- a vertex exactly on a spot cone (c = cos(cutoff) in real numbers, spot-cutoff-vertices) may be lit or
  unlit: both float32 roundings are accepted, nothing in between (measured on llvmpipe: per-vertex lighting
  leaves all 12 unlit, as exact arithmetic does; Phong shading, whose P at the vertex's pixel is
  interpolated, lights 5 of them; a naive normalize() lights all 12); on a 90 degree cone's edge c = 0
  exactly and the vertex is unlit (spot-cutoff-90).
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from _naive import naive_shaders, render_files

from grader.engine.render import Frame, Renderer, scene_matrices
from grader.engine.shaders import REFERENCE_DIR
from grader.spec.scene import (
    SCENES_DIR,
    LightingModel,
    Scene,
    Shading,
    SpecularModel,
    all_models,
    load_scene,
    parse_scene,
)

HARD_DIR = SCENES_DIR / "hard"
PATHS: dict[str, Path] = {p.stem: p for p in sorted(HARD_DIR.glob("*.toml"))}


@functools.cache
def scene(name: str) -> Scene:
    return load_scene(PATHS[name])


def variant(name: str, edit: Callable[[dict], None], *, same_effects: bool = False) -> Scene:
    """The hard scene `name` with its decoded TOML changed by `edit`; `same_effects` declares the original
    scene's effects, so the variant is drawn by exactly the same reference program."""
    data = tomllib.loads(PATHS[name].read_text(encoding="utf-8"))
    data.setdefault("name", name)
    edit(data)
    if same_effects:
        data["effects"] = sorted(e.value for e in scene(name).effects)
    return parse_scene(data, source=f"{PATHS[name]} (test variant)")


def only_object(name: str, object_name: str) -> Scene:
    def edit(d: dict) -> None:
        d["objects"] = [o for o in d["objects"] if o.get("name") == object_name]
    return variant(name, edit, same_effects=True)


def model_id(model: LightingModel) -> str:
    return str(model).replace("/", "-")


def reference(renderer: Renderer, s: Scene, model: LightingModel) -> Frame:
    return renderer.render_reference(s, model)


# --- geometry of pixels ---------------------------------------------------------------------------------------

def pixel_rays(s: Scene) -> tuple[np.ndarray, np.ndarray]:
    """World-space origin (the eye) and direction (H, W, 3) of the ray through every pixel centre."""
    w, h = s.image.width, s.image.height
    inverse = np.linalg.inv(scene_matrices(s)["view_projection"])
    cols, rows = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    ndc = np.stack([cols / w * 2 - 1, 1 - rows / h * 2], -1)

    def unproject(z: float) -> np.ndarray:
        p = np.concatenate([ndc, np.full((h, w, 1), z), np.ones((h, w, 1))], -1) @ inverse.T
        return p[..., :3] / p[..., 3:]

    origin = np.broadcast_to(np.asarray(s.camera.eye, float), (h, w, 3))
    return origin, unproject(1.0) - unproject(-1.0)


def on_plane(s: Scene, axis: int, value: float) -> np.ndarray:
    """The point (H, W, 3) where each pixel's ray meets the plane `coordinate[axis] = value`."""
    origin, direction = pixel_rays(s)
    t = (value - origin[..., axis]) / direction[..., axis]
    return origin + t[..., None] * direction


def sphere_normals(s: Scene, centre, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Analytic unit normals (H, W, 3) where each pixel's ray first hits a sphere, and the hit mask."""
    origin, direction = pixel_rays(s)
    d = direction / np.linalg.norm(direction, axis=-1, keepdims=True)
    oc = origin - np.asarray(centre, float)
    b = (oc * d).sum(-1)
    disc = b * b - ((oc * oc).sum(-1) - radius * radius)
    hit = disc > 0
    t = -b - np.sqrt(np.where(hit, disc, 0.0))
    return (oc + t[..., None] * d) / radius, hit


def pixel_of(s: Scene, point, *, exact: bool = True) -> tuple[int, int]:
    """(row, column) of the pixel a world point projects to; `exact`: it must project to the pixel's centre."""
    clip = scene_matrices(s)["view_projection"] @ np.array([*point, 1.0])
    x, y = clip[:2] / clip[3]
    col = (x + 1) / 2 * s.image.width - 0.5
    row = (1 - y) / 2 * s.image.height - 0.5
    if exact:
        assert abs(col - round(col)) < 1e-3 and abs(row - round(row)) < 1e-3, f"{point} is not at a pixel centre"
    return int(round(row)), int(round(col))


def ambient_of(s: Scene, material_index: int = 0) -> np.ndarray:
    """Ma * (global ambient + sum of the lights' ambient): the colour of an unlit point (no attenuation)."""
    la = np.asarray(s.global_ambient, float) + sum(np.asarray(l.ambient, float) for l in s.lights)
    return np.asarray(s.objects[material_index].material.ambient, float) * la


def assert_close(actual: np.ndarray, expected, atol: float, what: str) -> None:
    actual = np.asarray(actual, np.float64)
    assert actual.size, f"{what}: no pixels to check"
    err = np.abs(actual - np.asarray(expected, np.float64))
    err = np.where(np.isnan(err), np.inf, err)
    bad = err.reshape(-1, actual.shape[-1]).max(-1) > atol if actual.ndim > 1 else err > atol
    assert not bad.any(), (f"{what}: {int(bad.sum())} of {bad.size} pixels off by more than {atol:g} "
                           f"(worst {float(err.max()):.6g})")


def assert_finite_and_in_range(frame: Frame) -> None:
    c = frame.colour
    assert frame.coverage.any(), "nothing was drawn"
    nan, inf = np.isnan(c).any(-1), np.isinf(c).any(-1)
    assert not nan.any() and not inf.any(), f"{int(nan.sum())} pixels with NaN, {int(inf.sum())} with Inf"
    low, high = (c < 0).any(-1), (c > 1).any(-1)
    assert not low.any() and not high.any(), (
        f"values outside [0, 1]: {int(low.sum())} pixels below 0, {int(high.sum())} above 1 "
        f"(range {float(c.min()):.6g} .. {float(c.max()):.6g})")
    assert (c[frame.coverage][:, 3] == 1.0).all(), "alpha is not 1 on covered pixels"


def covered_in_both(a: Frame, b: Frame, erode: int = 1) -> np.ndarray:
    """Pixels whose (2 erode + 1)^2 neighbourhood is covered in both frames."""
    both = a.coverage & b.coverage
    out = both.copy()
    h, w = both.shape
    padded = np.pad(both, erode)
    for dy in range(-erode, erode + 1):
        for dx in range(-erode, erode + 1):
            out &= padded[erode + dy: erode + dy + h, erode + dx: erode + dx + w]
    return out


# --- the checks, one per hard scene ---------------------------------------------------------------------------

Check = Callable[[Renderer, Frame, LightingModel], None]
CHECKS: dict[str, Check] = {}


def check(name: str) -> Callable[[Check], Check]:
    def register(fn: Check) -> Check:
        CHECKS[name] = fn
        return fn
    return register


@check("grazing-light")
def _grazing(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """N.L = 0 exactly on the floor: ambient only (no diffuse, and no specular although N.H > 0)."""
    s = scene("grazing-light")
    floor = reference(renderer, only_object("grazing-light", "floor"), model).coverage
    ball = reference(renderer, only_object("grazing-light", "ball"), model).coverage
    visible = floor & ~ball
    assert visible.sum() > 2000
    assert_close(frame.rgb[visible], ambient_of(s, 0), 1e-6, "floor grazed by the light (N.L = 0)")
    # the same light does light the ball (its +x side)
    assert frame.rgb[ball].max() > ambient_of(s, 1).max() + 0.3


@check("light-behind")
def _behind(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """Both lights are behind the plane: every pixel is ambient only, no specular leak."""
    s = scene("light-behind")
    assert_close(frame.rgb[frame.coverage], ambient_of(s), 1e-6, "plane lit from behind")


@check("shininess-zero")
def _shininess_zero(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """No diffuse term: unlit points are Ma La, lit points (N.L > 0) Ma La + Ms Ls exactly, since x^0 = 1
    wherever N.L > 0, including where cos_beta <= 0 (Phong's R.V on the rim)."""
    s = scene("shininess-zero")
    light, material = s.lights[0], s.objects[0].material
    unlit = ambient_of(s)
    lit = unlit + np.multiply(material.specular, light.specular)
    rgb = frame.rgb[frame.coverage].astype(np.float64)
    # a pixel's position between unlit (0) and lit (1), from the channel that differs most
    k = int(np.argmax(lit - unlit))
    t = (rgb[:, k] - unlit[k]) / (lit[k] - unlit[k])
    assert_close(rgb, unlit + t[:, None] * (lit - unlit), 1e-5, "pixels on the unlit-lit line")
    if model.shading is Shading.GOURAUD:
        assert (t > -1e-5).all() and (t < 1 + 1e-5).all(), "Gouraud pixels outside [unlit, lit]"
    else:
        two_valued = (np.abs(t) < 1e-5) | (np.abs(t - 1) < 1e-5)
        assert two_valued.all(), f"{int((~two_valued).sum())} pixels neither unlit nor fully lit"
    # where the (analytic) sphere has N.L clearly > 0 the pixel is fully lit
    normals, hit = sphere_normals(s, (0, 0, 0), 1.0)
    to_light = np.asarray(light.to_light) / np.linalg.norm(light.to_light)
    margin = 0.1 if model.shading is Shading.PHONG else 0.3
    clearly_lit = hit & frame.coverage & ((normals @ to_light) > margin)
    clearly_unlit = hit & frame.coverage & ((normals @ to_light) < -margin)
    assert clearly_lit.sum() > 1000 and clearly_unlit.sum() > 50
    assert_close(frame.rgb[clearly_lit], lit, 1e-5, "points with N.L > 0: full specular colour")
    assert_close(frame.rgb[clearly_unlit], unlit, 1e-6, "points with N.L < 0: ambient only")


@check("shininess-10000")
def _shininess_10000(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """x^10000 is exactly 0 away from a tiny highlight at the mirror point; per-vertex lighting misses it."""
    s = scene("shininess-10000")

    def matte(d: dict) -> None:
        d["objects"][0]["material"]["specular"] = [0.0, 0.0, 0.0]
    twin = reference(renderer, variant("shininess-10000", matte, same_effects=True), model)
    both = frame.coverage & twin.coverage
    diff = (frame.rgb - twin.rgb)[both]
    assert (diff > -1e-6).all(), "specular made a pixel darker"
    if model.shading is not Shading.PHONG:
        assert_close(frame.rgb[both], twin.rgb[both], 1e-6, "per-vertex lighting: no highlight at vertices")
        return
    spot = np.zeros(both.shape, bool)
    spot[both] = diff.max(-1) > 0.01
    assert 1 <= spot.sum() <= 0.01 * both.sum(), f"highlight covers {int(spot.sum())} pixels"
    assert diff.max() > 0.5, "the highlight's peak is missing"
    # the highlight peaks at the mirror point of the light in the plane: (0, 0, 0.5) for these positions
    peak = np.unravel_index(np.argmax(np.where(both, (frame.rgb - twin.rgb).max(-1), -1)), both.shape)
    mirror = scene_matrices(s)["view_projection"] @ np.array([0.0, 0.0, 0.5, 1.0])
    x, y = mirror[:2] / mirror[3]
    col, row = (x + 1) / 2 * s.image.width - 0.5, (1 - y) / 2 * s.image.height - 0.5
    assert np.hypot(peak[0] - row, peak[1] - col) < 1.5, f"peak at {peak}, mirror point at {(row, col)}"


@check("point-light-near")
def _point_light_near(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """1e-4 from the light the factor 1/d^2 is 1e8: the pixel is clamped to exactly 1 (not Inf); it
    fades within the plane."""
    s = scene("point-light-near")
    row, col = pixel_of(s, (0.0, 0.0, 0.0))  # the vertex right under the light, at a pixel centre
    if model.shading is Shading.FLAT:
        assert (frame.rgb == 1.0).all(-1).any(), "no saturated triangle next to the light"
    else:
        # exactly 1 (not Inf); Gouraud: up to a few ulp above, see KNOWN_BUGS
        assert (np.abs(frame.rgb[row, col] - 1.0) < 1e-6).all(), f"under the light: {frame.rgb[row, col]}"
    points = on_plane(s, 1, 0.0)
    far = frame.coverage & (np.hypot(points[..., 0], points[..., 2]) > 1.0)
    assert far.sum() > 1000 and frame.rgb[far].max() < 0.4


def _directional_twin(name: str) -> Scene:
    """The scene with its (far) point light replaced by the directional light it approximates: towards
    the light's position, colours times its attenuation there."""
    light = scene(name).lights[0]
    position = np.asarray(light.position, float)
    distance = float(np.linalg.norm(position))
    k0, k1, k2 = light.attenuation
    factor = 1.0 / (k0 + k1 * distance + k2 * distance * distance)

    def edit(d: dict) -> None:
        (l,) = d["lights"]
        d["lights"] = [{"type": "directional", "to_light": list(position / distance),
                        **{k: [factor * c for c in l[k]] for k in ("ambient", "diffuse", "specular")
                           if k in l}}]
        for k in ("diffuse", "specular"):  # defaults of 1, scaled
            d["lights"][0].setdefault(k, [factor] * 3)
    return variant(name, edit)


@check("point-light-far")
def _point_light_far(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """A point light 1e6 away with attenuation 2/3 there is the directional light (1, 1, 1) at 2/3."""
    twin = reference(renderer, _directional_twin("point-light-far"), model)
    both = frame.coverage & twin.coverage
    assert_close(frame.rgb[both], twin.rgb[both], 2e-4, "point light at 1e6 vs directional light")


@check("point-light-1e20")
def _point_light_1e20(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """A point light 1e20 away (|to_light|^2 overflows float32) is the directional light (1, 1, 1), x2."""
    twin = reference(renderer, _directional_twin("point-light-1e20"), model)
    both = frame.coverage & twin.coverage
    assert_close(frame.rgb[both], twin.rgb[both], 2e-4, "point light at 1e20 vs directional light")


def _unit_scale_twin(name: str, k: float) -> Scene:
    """Every length of the scene divided by k: objects at scale 1, camera, near/far and lights to match."""
    def edit(d: dict) -> None:
        cam = d["camera"]
        for key in ("eye", "target"):
            cam[key] = [c / k for c in cam[key]]
        cam["near"], cam["far"] = cam["near"] / k, cam["far"] / k
        for light in d["lights"]:
            if "position" in light:
                light["position"] = [c / k for c in light["position"]]
        for obj in d["objects"]:
            t = obj["transform"]
            t["translate"] = [c / k for c in t["translate"]]
            t["scale"] = t["scale"] / k
    return variant(name, edit, same_effects=True)


def _same_as_unit_scale(renderer: Renderer, frame: Frame, model: LightingModel, name: str, k: float) -> None:
    twin = reference(renderer, _unit_scale_twin(name, k), model)
    assert abs(int(frame.coverage.sum()) - int(twin.coverage.sum())) <= 0.01 * twin.coverage.sum()
    interior = covered_in_both(frame, twin)
    err = np.abs(frame.rgb - twin.rgb).max(-1)[interior]
    # flat shading: a pixel on a triangle edge may fall into the neighbouring triangle after rounding
    allowed = 0.02 if model.shading is Shading.FLAT else 0.0
    assert (err > 2 / 255).mean() <= allowed, f"{int((err > 2 / 255).sum())} pixels differ from the twin"
    assert np.median(err) < 1e-4


@check("scale-tiny")
def _scale_tiny(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """Scale 1e-3 (and everything else to match) gives the image of the unit-size scene."""
    _same_as_unit_scale(renderer, frame, model, "scale-tiny", 1e-3)


@check("scale-huge")
def _scale_huge(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """Scale 1e3 (and everything else to match) gives the image of the unit-size scene."""
    _same_as_unit_scale(renderer, frame, model, "scale-huge", 1e3)


@check("nonuniform-scale")
def _nonuniform(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """The top of a sphere squashed by (1, 0.001, 1) shades like a flat disc at the same place: the normal
    matrix makes its normals +y (the model matrix would make them almost horizontal)."""
    s = scene("nonuniform-scale")

    def flatten(d: dict) -> None:
        d["objects"][0]["mesh"] = {"kind": "plane", "size": 2.0, "tessellation": 32}
        d["objects"][0]["transform"] = {"translate": [0.0, 0.0005, 0.0]}
    twin = reference(renderer, variant("nonuniform-scale", flatten, same_effects=True), model)
    points = on_plane(s, 1, 0.0)
    centre = frame.coverage & twin.coverage & (np.hypot(points[..., 0], points[..., 2]) < 0.7)
    assert centre.sum() > 800
    err = np.abs(frame.rgb - twin.rgb).max(-1)[centre]
    assert err.max() < 6 / 255 and np.median(err) < 2 / 255, f"worst {err.max():.4f}, median {np.median(err):.4f}"
    # and the disc is not lit as if its normals were horizontal: it is brighter than ambient + half diffuse
    assert frame.rgb[centre].mean() > ambient_of(s).mean() + 0.3


def _point_twin(name: str) -> Scene:
    """The spot scene with its spot made a point light at the same place (no cone)."""
    def edit(d: dict) -> None:
        for light in d["lights"]:
            light["type"] = "point"
            for k in ("spot_direction", "spot_cutoff_deg", "spot_exponent"):
                light.pop(k, None)
    return variant(name, edit)


def _grid_triangles(half: int):
    """Centroids and provoking (last) vertices of the plane mesh's triangles, integer grid -half..half."""
    for i in range(-half, half):
        for j in range(-half, half):
            # vertex (i, j) = (x, 0, z); triangles (a, b, c) and (a, c, d), see grader/meshes._grid
            yield (i + 1 / 3, j + 2 / 3), (i + 1, j + 1)
            yield (i + 2 / 3, j + 1 / 3), (i + 1, j)


def _spot_check(renderer: Renderer, frame: Frame, model: LightingModel, name: str, half: int,
                factor: Callable[[np.ndarray, np.ndarray], np.ndarray],
                on_cone: Callable[[int, int], bool], either_on_cone: bool,
                clear: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> list[tuple[int, int, bool]]:
    """Compare a spot scene on the integer-grid plane with its point-light twin: a point's colour is
    ambient + f (twin - ambient), f its spot factor `factor(x, z)` (c^exponent inside the cone, 0 outside,
    and for a vertex on the cone's edge the value it has if counted inside). Vertices with `on_cone` must
    be unlit, or (`either_on_cone`) may be either. Flat: each triangle's pixel at its centroid has its
    provoking vertex's colour; Gouraud and Phong: the pixel at a vertex has the vertex's colour; Phong also:
    every pixel with `clear(x, z)` (away from the cone's edge). Returns (i, j, lit) of the on-cone vertices."""
    s = scene(name)
    twin = reference(renderer, _point_twin(name), model)
    amb = ambient_of(s)
    decisions = []
    if model.shading is Shading.FLAT:
        samples = list(_grid_triangles(half))
    else:  # the plane's border vertices lie on its edge, where coverage is the rasteriser's choice
        samples = [((float(i), float(j)), (i, j)) for i in range(1 - half, half) for j in range(1 - half, half)]
    for (px, pz), (i, j) in samples:
        row, col = pixel_of(s, (px, 0.0, pz), exact=model.shading is not Shading.FLAT)
        assert frame.coverage[row, col]
        value, twin_value = frame.rgb[row, col].astype(float), twin.rgb[row, col].astype(float)
        f = float(factor(np.float64(i), np.float64(j)))
        lit = amb + f * (twin_value - amb)
        is_lit = np.abs(value - lit).max() < 2e-4
        is_unlit = np.abs(value - amb).max() < 1e-6
        where = f"vertex ({i}, 0, {j}) at pixel ({row}, {col}): {value}"
        if on_cone(i, j):
            assert is_unlit or (either_on_cone and is_lit), (
                f"on-cone {where}, expected ambient {amb}" + (f" or lit {lit}" if either_on_cone else ""))
            decisions.append((i, j, bool(is_lit and not is_unlit)))
        elif f > 0:
            assert is_lit, f"inside {where}, expected {lit}"
        else:
            assert is_unlit, f"outside {where}, expected ambient {amb}"
    if model.shading is Shading.PHONG:
        points = on_plane(s, 1, 0.0)
        x, z = points[..., 0], points[..., 2]
        sel = frame.coverage & twin.coverage & clear(x, z)
        want = amb + factor(x, z)[..., None] * (twin.rgb - amb)
        assert sel.sum() > 0.8 * frame.coverage.sum()
        assert_close(frame.rgb[sel], want[sel], 2e-4, "pixels clearly inside or outside the cone")
    return decisions


@check("spot-cutoff-vertices")
def _spot_vertices(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """45 degree cone through 12 vertices exactly: those may be lit or unlit, everything else is exact."""
    s = scene("spot-cutoff-vertices")
    light = s.lights[0]
    h = light.position[1]

    def factor(x, z):  # c^exponent where x^2 + z^2 <= h^2 (the cone and its edge), else 0
        r2 = x * x + z * z
        return np.where(r2 <= h * h, (h / np.sqrt(r2 + h * h)) ** light.spot_exponent, 0.0)

    def on_cone(i, j):
        return i * i + j * j == 25

    assert sum(on_cone(i, j) for i in range(-7, 8) for j in range(-7, 8)) == 12
    decisions = _spot_check(renderer, frame, model, "spot-cutoff-vertices", 7, factor, on_cone, True,
                            lambda x, z: np.abs(np.hypot(x, z) - h) > 0.1)
    assert len(decisions) == (12 if model.shading is not Shading.FLAT else
                              sum(on_cone(*v) for _, v in _grid_triangles(7)))


@check("spot-cutoff-90")
def _spot_90(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """90 degree cone pointing along +x: x > 0 lit as by a point light (exponent 0), x < 0 ambient only;
    the vertex row x = 0 on the cone's edge (c = 0 exactly, cos 90 degrees = 6.1e-17) is unlit."""
    decisions = _spot_check(renderer, frame, model, "spot-cutoff-90", 4,
                            lambda x, z: np.where(x > 0, 1.0, 0.0), lambda i, j: i == 0, False,
                            lambda x, z: np.abs(x) > 0.05)
    assert decisions and not any(lit for *_, lit in decisions)


@check("near-plane")
def _near_plane(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """Near 1e-3, far 100: each pixel shows the nearest object (bead, then sphere, then wall), shaded as
    when drawn alone."""
    alone = {n: reference(renderer, only_object("near-plane", n), model) for n in ("bead", "sphere", "wall")}
    bead = alone["bead"].coverage
    sphere = alone["sphere"].coverage & ~bead
    wall = alone["wall"].coverage & ~bead & ~sphere
    assert bead.sum() > 200 and sphere.sum() > 1000 and wall.sum() > 1000
    assert (bead | sphere | wall).all() and frame.coverage.all()
    for n, mask in (("bead", bead), ("sphere", sphere), ("wall", wall)):
        assert_close(frame.rgb[mask], alone[n].rgb[mask], 0.0, f"{n} pixels vs the {n} drawn alone")


@check("degenerate-mesh")
def _degenerate(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """Zero-area triangles draw nothing; zero normals give N = 0 (ambient only) at the vertices that have
    them; an interpolated normal (0, 0, w) renormalises to (0, 0, 1)."""
    s = scene("degenerate-mesh")

    def unit_normals(d: dict) -> None:
        normals = d["objects"][0]["mesh"]["normals"]
        for k in range(4, 8):
            normals[k] = [0.0, 0.0, 1.0]
    twin = reference(renderer, variant("degenerate-mesh", unit_normals, same_effects=True), model)
    amb = ambient_of(s)
    points = on_plane(s, 2, 0.0)
    x, y = points[..., 0], points[..., 1]
    m = 0.08  # two pixels
    rows = np.abs(y) < 0.6 - m
    left = frame.coverage & rows & (x > -2.1 + m) & (x < -0.8 - m)
    middle = frame.coverage & rows & (x > -0.65 + m) & (x < 0.65 - m)
    right = frame.coverage & rows & (x > 0.8 + m) & (x < 2.1 - m)
    assert left.sum() > 300 and middle.sum() > 300 and right.sum() > 300
    assert_close(frame.rgb[left], amb, 1e-6, "panel with only zero normals")
    assert (frame.rgb[right] > amb + 0.1).all(), "the proper panel is lit"
    value, lit = frame.rgb[middle].astype(float), twin.rgb[middle].astype(float)
    if model.shading is Shading.PHONG:
        assert_close(value, lit, 1e-6, "half-zero panel, per fragment: as with unit normals")
    elif model.shading is Shading.GOURAUD:
        assert (value >= amb - 1e-6).all() and (value <= lit + 1e-6).all(), "between ambient and lit"
        assert (value.max(-1) > amb.max() + 0.05).mean() > 0.3 and (np.abs(value - amb).max(-1) < 0.05).any()
    else:
        is_amb = np.abs(value - amb).max(-1) < 1e-6
        is_lit = np.abs(value - lit).max(-1) < 1e-6
        assert (is_amb | is_lit).all() and is_amb.sum() > 100 and is_lit.sum() > 100

    def no_degenerate(d: dict) -> None:
        d["objects"][0]["mesh"]["indices"] = d["objects"][0]["mesh"]["indices"][:6]
    clean = reference(renderer, variant("degenerate-mesh", no_degenerate, same_effects=True), model)
    np.testing.assert_array_equal(frame.coverage, clean.coverage)
    assert_close(frame.rgb, clean.rgb, 0.0, "image without the zero-area triangles")


@check("lights-exceed-one")
def _exceed_one(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """The sum of the single-light images, clamped per channel: each light alone stays below 1."""
    s = scene("lights-exceed-one")
    total = np.zeros_like(frame.rgb, dtype=np.float64)
    for k in range(len(s.lights)):
        def single(d: dict, k: int = k) -> None:
            d["lights"] = [d["lights"][k]]
            if k:
                d["global_ambient"] = [0.0, 0.0, 0.0]  # counted once, with the first light
        alone = reference(renderer, variant("lights-exceed-one", single, same_effects=True), model)
        np.testing.assert_array_equal(alone.coverage, frame.coverage)
        assert alone.rgb.max() < 0.99, f"light {k} alone already saturates: the scene is wrong"
        total += alone.rgb
    cov = frame.coverage
    assert (total[cov] > 1).any(axis=-1).mean() > 0.05, "the lights do not exceed 1 together"
    expected = np.clip(total[cov], 0, 1)
    if model.shading is Shading.GOURAUD:
        # clamped per vertex, then interpolated: at most the clamped interpolated sum (min(1, x) is
        # concave), equal to it where no vertex of the triangle saturates
        assert (frame.rgb[cov] <= expected + 1e-4).all(), "Gouraud pixel above the clamped sum"
        assert (np.abs(frame.rgb[cov] - expected).max(-1) < 1e-4).mean() > 0.5
    else:
        assert_close(frame.rgb[cov], expected, 1e-4, "clamped sum of the single lights")
    # clamping is per channel (red saturates while blue does not), not a rescaling of the colour
    rgb = frame.rgb[cov]
    assert ((rgb[:, 0] == 1.0) & (rgb[:, 2] < 0.8)).sum() > 50


@check("extreme-normals")
def _extreme_normals(renderer: Renderer, frame: Frame, model: LightingModel) -> None:
    """Normals of length 1e30 and 1e-30 shade exactly like unit normals."""
    def unit(d: dict) -> None:
        n = np.asarray(d["objects"][0]["mesh"]["normals"], float)
        d["objects"][0]["mesh"]["normals"] = (n / np.linalg.norm(n, axis=1, keepdims=True)).tolist()
    twin = reference(renderer, variant("extreme-normals", unit, same_effects=True), model)
    np.testing.assert_array_equal(frame.coverage, twin.coverage)
    assert_close(frame.rgb[frame.coverage], twin.rgb[frame.coverage], 2e-5, "1e30 / 1e-30 normals vs unit")


# --- tests ------------------------------------------------------------------------------------------------------

CASES = [pytest.param(name, model, id=f"{name}-{model_id(model)}")
         for name in PATHS for model in all_models(scene(name).effects)]


def test_hard_scenes_are_there_and_described():
    assert len(PATHS) >= 12
    for name in PATHS:
        s = scene(name)
        assert len(s.description) > 80, f"{name}: say what the scene stresses"
        assert s.image.width * s.image.height <= 160 * 160, f"{name}: keep hard scenes small"
    defaults = [scene(n).default_model for n in PATHS]
    assert {m.shading for m in defaults} == set(Shading)
    assert {m.specular for m in defaults} == set(SpecularModel)


def test_every_hard_scene_has_a_check():
    assert set(CHECKS) == set(PATHS)


@pytest.mark.parametrize("name, model", CASES)
def test_finite_and_in_range(renderer, gl, name, model):
    assert_finite_and_in_range(reference(renderer, scene(name), model))


@pytest.mark.parametrize("name, model", CASES)
def test_behaviour(renderer, gl, name, model):
    CHECKS[name](renderer, reference(renderer, scene(name), model), model)


# --- naive forms fail ---------------------------------------------------------------------------------------

ALL = "all"
PHONG_SHADING = [LightingModel.parse("phong/phong"), LightingModel.parse("phong/blinn-phong")]
PHONG_SPECULAR = [LightingModel.parse(m) for m in ("flat/phong", "gouraud/phong", "phong/phong")]

# (naive form, scene, models where it is shown failing on llvmpipe) -- measured; see tests/_naive.py
NAIVE_FAILURES = [
    ("normalize", "extreme-normals", ALL),      # dot() of a 1e30 normal is Inf -> N = 0; of 1e-30, 0 -> Inf
    ("normalize", "point-light-1e20", ALL),     # |to_light|^2 = 1e40 is Inf -> L = 0: no diffuse, no specular
    ("normalize", "degenerate-mesh", PHONG_SHADING),  # normalize(0) = NaN poisons the interpolated normal
    ("length", "point-light-1e20", ALL),        # d = Inf, k1 d = 0 * Inf = NaN in the attenuation
    ("pow", "shininess-zero", PHONG_SPECULAR),  # pow(0, 0) where R.V <= 0 on the lit rim: not 1
    ("ungated", "light-behind", ALL),           # specular leaks through the back of the plane
    ("ungated", "grazing-light", ALL),          # N.L = 0 exactly but N.H, R.V > 0
    # values above 1 (up to 1e8 next to the near light) reach the framebuffer; per-vertex models are
    # clamped again after interpolation in reference.frag, so only per-fragment lighting shows it
    ("unclamped", "lights-exceed-one", PHONG_SHADING),
    ("unclamped", "point-light-near", PHONG_SHADING),
]

NAIVE_CASES = [pytest.param(form, name, model, id=f"{form}-{name}-{model_id(model)}")
               for form, name, models in NAIVE_FAILURES
               for model in (all_models(scene(name).effects) if models == ALL else models)]

_naive_folders: dict[str, Path] = {}


@pytest.fixture(scope="session")
def naive_folder(tmp_path_factory):
    def get(form: str) -> Path:
        if form not in _naive_folders:
            _naive_folders[form] = naive_shaders(tmp_path_factory.mktemp("naive"), [form])
        return _naive_folders[form]
    return get


def run_all_checks(renderer: Renderer, frame: Frame, name: str, model: LightingModel) -> None:
    assert_finite_and_in_range(frame)
    CHECKS[name](renderer, frame, model)


@pytest.mark.parametrize("form, name, model", NAIVE_CASES)
def test_naive_form_fails(renderer, gl, naive_folder, form, name, model):
    s = scene(name)
    run_all_checks(renderer, reference(renderer, s, model), name, model)  # the reference passes
    naive = render_files(renderer, s, model, naive_folder(form))
    with pytest.raises(AssertionError):
        run_all_checks(renderer, naive, name, model)


def test_naive_variants_really_differ_from_the_reference(tmp_path):
    """Each naive form rewrites the shader text it names (else the failures above would be vacuous)."""
    for form in ("normalize", "length", "pow", "ungated", "unclamped"):
        folder = naive_shaders(tmp_path / form, [form])
        original = "".join(p.read_text() for p in sorted(REFERENCE_DIR.iterdir()))
        changed = "".join(p.read_text() for p in sorted(folder.iterdir()))
        assert original != changed, form
