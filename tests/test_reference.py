"""The reference shaders proven against the float64 oracle (grader.engine.oracle), on every built-in scene.

For every scene of grader.spec.scene.builtin_scene_paths() (scenes/*.toml and scenes/hard/*.toml, whatever is
there when the tests are collected) and every lighting model that applies to it:

- the reference's float32 framebuffer holds no NaN or Inf and nothing outside [0, 1];
- on interior pixels (covered in both images, all 3x3 neighbours covered in both, and not `undecided` by
  the oracle) the reference is within 1/255 of the oracle;
- silhouettes: the coverages agree except within one pixel of an edge of both.

Spheres are also checked against the analytic ray cast (no tessellation), with a looser tolerance.

The lighting conventions (grader/spec/conventions.py) are checked the same way on the scenes where each shows
(CONVENTION_CASES), under every lighting model.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from grader.core.errors import SceneError
from grader.engine import oracle
from grader.engine.render import Frame, Renderer
from grader.spec.conventions import Conventions
from grader.spec.scene import SCENES_DIR, LightingModel, Scene, Shading, all_models, builtin_scene_paths, load_scene

TOLERANCE = 1.0 / 255.0
#: The oracle may leave at most this share of the covered pixels undecided (it must not hide a scene). The
#: most measured: hard/spot-cutoff-vertices, Gouraud, 17% (12 vertices exactly on the cone, by design).
MAX_UNDECIDED = 0.25

SCENE_PATHS = builtin_scene_paths()


@cache
def scene_named(name: str) -> Scene:
    return load_scene(SCENE_PATHS[name])


def _cases() -> list:
    cases = []
    for name in SCENE_PATHS:
        try:
            models = all_models(scene_named(name).effects)
        except SceneError:  # a broken scene file fails its test (loading it again) rather than collection
            cases.append(pytest.param(name, None, id=name))
            continue
        cases += [pytest.param(name, str(m), id=f"{name}-{m}") for m in models]
    return cases


CASES = _cases()


def _stencil(mask: np.ndarray) -> list[np.ndarray]:
    """The 3x3 neighbourhood of every pixel, edges replicated beyond the image border."""
    p = np.pad(mask, 1, mode="edge")
    h, w = mask.shape
    return [p[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)]


def interior(mask: np.ndarray) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood is all in `mask`."""
    return np.logical_and.reduce(_stencil(mask))


def edge_band(mask: np.ndarray) -> np.ndarray:
    """Pixels within one pixel of an edge of `mask`: their 3x3 neighbourhood has both values."""
    stencil = _stencil(mask)
    return np.logical_or.reduce(stencil) & ~np.logical_and.reduce(stencil)


def render_both(renderer: Renderer, name: str, model_text: str | None
                ) -> tuple[Scene, LightingModel, Frame, oracle.OracleFrame]:
    scene = load_scene(SCENE_PATHS[name])  # a scene that failed at collection fails here, with its error
    model = LightingModel.parse(model_text) if model_text else scene.default_model
    reference = renderer.render_reference(scene, model, samples=0)
    return scene, model, reference, oracle.render(renderer, scene, model)


def where(err: np.ndarray, a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> str:
    """Where the largest error of `err` inside `mask` is, with both values there."""
    e = np.where(mask, err, -1.0)
    y, x = np.unravel_index(int(np.argmax(e)), e.shape)
    return (f"max error {err[y, x] * 255:.3f}/255 at pixel (row {y}, column {x}): reference "
            f"{np.round(a[y, x], 5).tolist()}, expected {np.round(b[y, x], 5).tolist()}; "
            f"{int((mask & (err > TOLERANCE)).sum())} of {int(mask.sum())} pixels above {TOLERANCE * 255:.0f}/255")


def test_every_builtin_scene_is_tested():
    tested = {c.values[0] for c in CASES}
    assert tested == set(builtin_scene_paths())
    assert {f"hard/{p.stem}" for p in (SCENES_DIR / "hard").glob("*.toml")} <= tested


@pytest.mark.parametrize("name, model_text", CASES)
def test_reference_matches_oracle(gl, renderer, name, model_text):
    scene, model, ref, orc = render_both(renderer, name, model_text)
    check_against_oracle(f"scene {name}, model {model}", ref, orc)


def check_against_oracle(label: str, ref: Frame, orc: oracle.OracleFrame) -> None:
    colour = ref.colour
    bad = ~np.isfinite(colour).all(axis=-1)
    assert not bad.any(), (f"{label}: {int(bad.sum())} pixels hold NaN/Inf, first at (row, column) "
                           f"{tuple(int(v) for v in np.argwhere(bad)[0])}")
    out = ((colour < 0.0) | (colour > 1.0)).any(axis=-1)
    assert not out.any(), (f"{label}: {int(out.sum())} pixels outside [0, 1], first at (row, column) "
                           f"{tuple(int(v) for v in np.argwhere(out)[0])}: {colour[tuple(np.argwhere(out)[0])]}")
    assert ref.coverage.any(), f"{label}: the reference covers no pixel"

    undecided = int((orc.undecided & ref.coverage).sum())
    assert undecided <= MAX_UNDECIDED * ref.coverage.sum(), (
        f"{label}: the oracle leaves {undecided} of {int(ref.coverage.sum())} covered pixels undecided")

    check = interior(ref.coverage) & interior(orc.coverage) & ~orc.undecided
    assert check.any(), f"{label}: no interior pixel to compare"
    err = np.abs(ref.rgb.astype(np.float64) - orc.colour).max(axis=-1)
    assert err[check].max() <= TOLERANCE, f"{label}: {where(err, ref.rgb, orc.colour, check)}"


#: Each convention on the scenes where it changes the image (and one where it should change nothing visible).
CONVENTION_SCENES = [
    (Conventions(specular_gating="none"), ["backlit-spheres", "specular-torus", "hard/light-behind"]),
    (Conventions(spot_edge="smooth"), ["spot-smooth-pawns", "spot-smooth-floor", "spot-smooth-side",
                                       "hard/spot-cutoff-90"]),
    (Conventions(renormalize="fragment"), ["normal-matrix-coarse", "normal-matrix", "normal-matrix-pawns",
                                           "diffuse-ellipsoids", "hard/nonuniform-scale"]),
    (Conventions(two_sided=True), ["two-sided-planes", "per-pixel-pawns", "hard/degenerate-mesh"]),
    (Conventions(specular_gating="none", spot_edge="smooth", renormalize="fragment", two_sided=True),
     ["spot-smooth-side", "two-sided-planes", "lighting-maps", "textured-checker"]),  # with textures too
]
CONVENTION_CASES = [pytest.param(name, m, id=f"{name}-{m}") for conventions, names in CONVENTION_SCENES
                    for name in names for m in all_models(scene_named(name).effects, conventions)]


@pytest.mark.parametrize("name, model", CONVENTION_CASES)
def test_reference_matches_oracle_under_the_conventions(gl, renderer, name, model):
    scene = scene_named(name)
    ref = renderer.render_reference(scene, model, samples=0)
    orc = oracle.render(renderer, scene, model)
    check_against_oracle(f"scene {name}, model {model}", ref, orc)
    differ = ref.coverage ^ orc.coverage
    assert not (differ & ~(edge_band(ref.coverage) & edge_band(orc.coverage))).any(), f"{name} {model}: coverage"


def test_the_conventions_change_the_images_they_are_about(gl, renderer):
    """The convention cases have teeth: each convention changes its first scene's reference."""
    for conventions, names in CONVENTION_SCENES:
        scene = scene_named(names[0])
        lecture = renderer.render_reference(scene, scene.default_model, samples=0)
        other = renderer.render_reference(
            scene, scene.default_model.model_copy(update={"conventions": conventions}), samples=0)
        changed = (np.abs(lecture.rgb - other.rgb).max(axis=-1) > 4 / 255) & lecture.coverage
        assert changed.sum() > 100, (names[0], conventions.describe(), int(changed.sum()))


@pytest.mark.parametrize("name, model_text", CASES)
def test_reference_silhouettes_match_oracle(gl, renderer, name, model_text):
    scene, model, ref, orc = render_both(renderer, name, model_text)
    differ = ref.coverage ^ orc.coverage
    stray = differ & ~(edge_band(ref.coverage) & edge_band(orc.coverage))
    assert not stray.any(), (
        f"scene {name}, model {model}: coverage differs at {int(differ.sum())} pixels, {int(stray.sum())} of them "
        f"more than one pixel from a silhouette, first at (row, column) {tuple(int(v) for v in np.argwhere(stray)[0])}"
        f" (covered by the {'reference' if ref.coverage[tuple(np.argwhere(stray)[0])] else 'oracle'} only)")


# --- the analytic spheres -------------------------------------------------------------------------------------

def sphere_step(scene: Scene) -> float | None:
    """The largest angular step (radians) of the scene's sphere tessellations, None if not all smooth spheres."""
    if not all(o.mesh.kind == "sphere" and o.mesh.normals == "smooth" for o in scene.objects):
        return None
    return max(max(math.pi / o.mesh.stacks, 2.0 * math.pi / o.mesh.slices) for o in scene.objects)


#: Spheres at least this finely tessellated (angular step <= pi/16, i.e. 16 stacks x 32 slices) are
#: compared with the ray cast; coarser ones are built to show their facets.
FINE_STEP = math.pi / 16

#: Tessellated vs analytic sphere, Phong shading. The mesh puts the surface on chords (sag ~ h^2/8 of the
#: radius for angular step h) and interpolates normals across them (direction error ~ h^2), so smooth
#: shading differs by a few /255 where it changes fastest, in tight highlights; near a silhouette the sag
#: moves the hit point along the surface by sag * tan(view angle), so pixels seen at N.V < RAYCAST_GRAZING
#: (and their neighbours, which covers occlusion edges between spheres) are left out, as are pixels within
#: raycast_near(h) of a discontinuity (spot edge, specular terminator).
#: Measured (Mesa llvmpipe), max / mean error over the compared pixels, in /255:
#:   backlit-spheres (32x64)  phong 5.00 / 0.04 (near the terminator), blinn-phong 2.01 / 0.01
#:   specular-spheres (32x64, s = 8/32/128)  phong 4.82 / 0.11, blinn-phong 3.02 / 0.15 (the s = 128 highlight)
#:   hard/point-light-1e20 (24x48) 2.28 / 0.20; multiple-lights-spheres (32x64) 2.03 / 0.13;
#:   diffuse-spheres, ambient-diffuse-spheres (24x48) 1.83 / 0.19; hard/point-light-far 1.51 / 0.13;
#:   scaled-spheres-gouraud (24x48) 1.24 / 0.17; diffuse-ellipsoids (32x48) 1.08 / 0.11;
#:   hard/nonuniform-scale (48x96) 0.02 / 0.00; ambient-spheres and hard/shininess-zero (16x32) 0.00 / 0.00.
#: Without the grazing band: backlit-spheres 52.6 (terminator seen edge-on), scaled-spheres-gouraud 146
#: (touching spheres). Coarse, for contrast: flat-spheres (8x12 .. 16x24) 25.8 / 1.5, coarse-sphere (6x8)
#: 73.4 / 8.4.
RAYCAST_MAX = 6.0 / 255.0
RAYCAST_MEAN = 0.5 / 255.0
RAYCAST_GRAZING = 0.25


def raycast_near(step: float) -> float:
    """The band around a discontinuity (spot edge, specular terminator) where tessellated and analytic
    spheres may legitimately disagree: h^2 / 2, a few times their normals' difference (measured: the
    terminator of hard/shininess-zero, h = pi/16, needs 0.01; the spot edge of multiple-lights-spheres,
    h = pi/32, 0.005)."""
    return step * step / 2.0


def _sphere_cases() -> list:
    cases = []
    for c in CASES:
        name, model_text = c.values
        try:
            scene = scene_named(name)
        except SceneError:
            continue
        step = sphere_step(scene)
        model = LightingModel.parse(model_text)
        if step is not None and step <= FINE_STEP + 1e-12 and model.shading is Shading.PHONG:
            cases.append(pytest.param(name, model_text, id=f"{name}-{model_text}"))
    return cases


SPHERE_CASES = _sphere_cases()


def test_there_are_sphere_scenes_to_ray_cast():
    assert len(SPHERE_CASES) >= 4


@pytest.mark.parametrize("name, model_text", SPHERE_CASES)
def test_sphere_scenes_match_raycast(gl, renderer, name, model_text):
    scene = scene_named(name)
    model = LightingModel.parse(model_text)
    ref = renderer.render_reference(scene, model, samples=0)
    ray = oracle.raycast_spheres(scene, model, near=raycast_near(sphere_step(scene)), grazing=RAYCAST_GRAZING)
    label = f"scene {name}, model {model} vs ray cast"

    differ = ref.coverage ^ ray.coverage
    stray = differ & ~(edge_band(ref.coverage) & edge_band(ray.coverage))
    assert not stray.any(), f"{label}: {int(stray.sum())} coverage differences away from the silhouettes"

    check = interior(ref.coverage) & interior(ray.coverage) & ~ray.undecided
    assert check.sum() >= 0.6 * ref.coverage.sum(), f"{label}: too few pixels to compare"
    err = np.abs(ref.rgb.astype(np.float64) - ray.colour).max(axis=-1)
    mean = err[check].mean()
    assert mean <= RAYCAST_MEAN, f"{label}: mean error {mean * 255:.3f}/255 > {RAYCAST_MEAN * 255:.2f}/255"
    assert err[check].max() <= RAYCAST_MAX, (f"{label}: {where(err, ref.rgb, ray.colour, check)} "
                                             f"(tolerance {RAYCAST_MAX * 255:.0f}/255)")


def test_the_ray_cast_sees_a_coarse_tessellation(gl, renderer):
    """The comparison has teeth: the 6x8 sphere of `coarse-sphere` is far from the analytic one."""
    scene = scene_named("coarse-sphere")
    model = LightingModel.parse("phong/blinn-phong")
    ref = renderer.render_reference(scene, model, samples=0)
    ray = oracle.raycast_spheres(scene, model)
    check = interior(ref.coverage) & interior(ray.coverage)
    err = np.abs(ref.rgb.astype(np.float64) - ray.colour).max(axis=-1)[check]
    assert err.max() > 10 * RAYCAST_MAX and err.mean() > 4 * RAYCAST_MEAN
    assert (ref.coverage ^ ray.coverage).sum() > 100  # the octagonal silhouette
