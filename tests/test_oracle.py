"""grader.engine.oracle on its own: `shade` against values computed by hand (no GL), and the analytic sphere ray
cast."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grader.engine import oracle
from grader.spec.scene import Effect, LightingModel, Material, parse_scene

PHONG = LightingModel.parse("phong/phong")
BLINN = LightingModel.parse("phong/blinn-phong")
SQ2 = math.sqrt(0.5)


def make_scene(lights, *, eye=(0.0, 5.0, 0.0), up=(0.0, 0.0, -1.0), global_ambient=(0.0, 0.0, 0.0),
               material=None, effects=None, objects=None):
    data = {
        "name": "hand",
        "camera": {"eye": list(eye), "target": [0.0, 0.0, 0.0], "up": list(up)},
        "global_ambient": list(global_ambient),
        "lights": lights,
        "objects": objects or [{"mesh": {"kind": "plane"}, "material": material or {}}],
    }
    if effects is not None:
        data["effects"] = effects
    return parse_scene(data)


def material(ambient=(0.0, 0.0, 0.0), diffuse=(0.0, 0.0, 0.0), specular=(0.0, 0.0, 0.0), shininess=32.0):
    return Material(ambient=ambient, diffuse=diffuse, specular=specular, shininess=shininess)


def shade1(scene, model, P, N, mat):
    out = oracle.shade(scene, model, np.array([P], float), np.array([N], float), mat)
    assert out.shape == (1, 3) and out.dtype == np.float64
    return out[0]


UP = (0.0, 1.0, 0.0)
ORIGIN = (0.0, 0.0, 0.0)


# --- diffuse -------------------------------------------------------------------------------------------------

def test_light_straight_above_an_up_normal_gives_the_diffuse_colour():
    md = (0.7, 0.4, 0.2)
    scene = make_scene([{"type": "directional", "to_light": [0.0, 3.0, 0.0], "specular": [0, 0, 0]}],
                       material={"ambient": [0, 0, 0], "diffuse": list(md)})
    np.testing.assert_allclose(shade1(scene, None, ORIGIN, UP, material(diffuse=md)), md, rtol=0, atol=1e-15)


def test_diffuse_is_the_cosine_and_zero_from_behind():
    scene = make_scene([{"type": "directional", "to_light": [1.0, 1.0, 0.0], "specular": [0, 0, 0]}],
                       material={"ambient": [0, 0, 0], "diffuse": [1, 1, 1]})
    mat = material(diffuse=(1.0, 1.0, 1.0))
    np.testing.assert_allclose(shade1(scene, None, ORIGIN, UP, mat), [SQ2] * 3, atol=1e-15)
    np.testing.assert_allclose(shade1(scene, None, ORIGIN, (0.0, -1.0, 0.0), mat), [0.0] * 3, atol=0)


def test_zero_normal_gets_ambient_only():
    scene = make_scene([{"type": "directional", "to_light": [0.0, 1.0, 0.0], "ambient": [0.3, 0.3, 0.3]}],
                       material={"ambient": [1, 1, 1], "diffuse": [1, 1, 1], "specular": [1, 1, 1]})
    mat = material(ambient=(0.5, 0.5, 0.5), diffuse=(1, 1, 1), specular=(1, 1, 1), shininess=0.0)
    for model in (PHONG, BLINN):
        np.testing.assert_allclose(shade1(scene, model, ORIGIN, (0.0, 0.0, 0.0), mat), [0.15] * 3, atol=1e-15)


def test_global_and_light_ambient_add_and_the_sum_is_clamped():
    scene = make_scene([{"type": "directional", "to_light": [0.0, 1.0, 0.0], "ambient": [0.2, 0.4, 0.9],
                         "diffuse": [0.8, 0.8, 0.8], "specular": [0, 0, 0]}],
                       global_ambient=(0.1, 0.1, 0.1), material={"ambient": [1, 1, 1], "diffuse": [1, 1, 1]})
    out = shade1(scene, None, ORIGIN, UP, material(ambient=(0.5, 0.5, 0.5), diffuse=(0.5, 0.5, 0.5)))
    # 0.5 * (0.1 + a) + 0.5 * 0.8, blue 0.5 * 1.0 + 0.4 = 0.9; with diffuse 1.0 instead all exceed 1
    np.testing.assert_allclose(out, [0.55, 0.65, 0.9], atol=1e-15)
    out = shade1(scene, None, ORIGIN, UP, material(ambient=(1, 1, 1), diffuse=(1, 1, 1)))
    np.testing.assert_array_equal(out, [1.0, 1.0, 1.0])


# --- specular ------------------------------------------------------------------------------------------------

def spec_scene(to_light, eye):
    return make_scene([{"type": "directional", "to_light": list(to_light), "diffuse": [0, 0, 0]}], eye=eye,
                      material={"ambient": [0, 0, 0], "specular": [1, 1, 1]})


def test_phong_and_blinn_phong_differ_as_the_lecture_says():
    # L at 45 degrees, viewer straight above: Phong's R = reflect(-L, N) makes 45 degrees with V,
    # Blinn-Phong's H = normalize(L + V) makes 22.5 degrees with N.
    scene = spec_scene((1.0, 1.0, 0.0), (0.0, 5.0, 0.0))
    mat = material(specular=(1.0, 1.0, 1.0), shininess=4.0)
    np.testing.assert_allclose(shade1(scene, PHONG, ORIGIN, UP, mat), [SQ2 ** 4] * 3, atol=1e-15)
    np.testing.assert_allclose(shade1(scene, BLINN, ORIGIN, UP, mat), [math.cos(math.pi / 8) ** 4] * 3,
                               atol=1e-15)
    # the mirror direction: both are 1
    mirror = spec_scene((1.0, 1.0, 0.0), (-3.0, 3.0, 0.0))
    for model in (PHONG, BLINN):
        np.testing.assert_allclose(shade1(mirror, model, ORIGIN, UP, mat), [1.0] * 3, atol=1e-15)


def test_specular_is_the_lights_colour_times_the_materials():
    scene = make_scene([{"type": "directional", "to_light": [0, 1, 0], "diffuse": [0, 0, 0],
                         "specular": [0.5, 0.25, 1.0]}], material={"ambient": [0, 0, 0], "specular": [1, 1, 1]})
    out = shade1(scene, PHONG, ORIGIN, UP, material(specular=(0.8, 0.8, 0.4), shininess=10.0))
    np.testing.assert_allclose(out, [0.4, 0.2, 0.4], atol=1e-15)


def test_no_specular_where_n_dot_l_is_not_positive():
    # light below the surface, viewer in the mirror direction of the light through the surface
    mat = material(specular=(1, 1, 1), shininess=0.0)
    below = spec_scene((1.0, -1.0, 0.0), (-3.0, -3.0, 0.0))
    grazing = spec_scene((1.0, 0.0, 0.0), (-3.0, 3.0, 0.0))
    for model in (PHONG, BLINN):
        np.testing.assert_array_equal(shade1(below, model, ORIGIN, UP, mat), [0.0] * 3)
        np.testing.assert_array_equal(shade1(grazing, model, ORIGIN, UP, mat), [0.0] * 3)


def test_shininess_zero_gives_factor_one_wherever_lit():
    mat0 = material(specular=(1, 1, 1), shininess=0.0)
    mat2 = material(specular=(1, 1, 1), shininess=2.0)
    # R = (-1, 1, 0)/sqrt2; V = (1, 1, 0)/sqrt2: R.V = 0 exactly (the naive pow(0, 0))
    ortho = spec_scene((1.0, 1.0, 0.0), (2.0, 2.0, 0.0))
    # V = (1, 0.2, 0)/|.|: R.V < 0
    away = spec_scene((1.0, 1.0, 0.0), (5.0, 1.0, 0.0))
    for scene in (ortho, away):
        np.testing.assert_array_equal(shade1(scene, PHONG, ORIGIN, UP, mat0), [1.0] * 3)
        np.testing.assert_allclose(shade1(scene, PHONG, ORIGIN, UP, mat2), [0.0] * 3, atol=1e-15)
    assert oracle.power(np.array([0.0, -0.5, 0.3]), 0.0).tolist() == [1.0, 1.0, 1.0]
    assert oracle.power(np.array([0.0, -0.5, 0.25]), 0.5).tolist() == [0.0, 0.0, 0.5]


# --- spot and attenuation ------------------------------------------------------------------------------------

def spot_scene(cutoff=30.0, exponent=2.0):
    return make_scene([{"type": "spot", "position": [0.0, 2.0, 0.0], "spot_direction": [0.0, -5.0, 0.0],
                        "spot_cutoff_deg": cutoff, "spot_exponent": exponent, "ambient": [0.25, 0.25, 0.25],
                        "specular": [0, 0, 0]}],
                      material={"ambient": [1, 1, 1], "diffuse": [1, 1, 1]})


def test_spot_inside_and_outside_the_cone():
    scene = spot_scene()
    assert Effect.SPOT in scene.effects and Effect.ATTENUATION not in scene.effects
    mat = material(ambient=(0.4, 0.4, 0.4), diffuse=(0.5, 0.5, 0.5))
    ambient = 0.4 * 0.25
    # on the axis: c = 1, N.L = 1
    np.testing.assert_allclose(shade1(scene, None, ORIGIN, UP, mat), [ambient + 0.5] * 3, atol=1e-15)
    # 20 degrees off the axis: c = N.L = cos 20, factor c^2
    x = 2.0 * math.tan(math.radians(20.0))
    c = math.cos(math.radians(20.0))
    np.testing.assert_allclose(shade1(scene, None, (x, 0.0, 0.0), UP, mat), [ambient + 0.5 * c ** 3] * 3,
                               atol=1e-15)
    # 40 degrees: outside the 30 degree cone, ambient only (the spot does not scale ambient)
    x = 2.0 * math.tan(math.radians(40.0))
    np.testing.assert_allclose(shade1(scene, None, (x, 0.0, 0.0), UP, mat), [ambient] * 3, atol=1e-15)


def test_spot_exponent_zero_is_a_hard_edged_cone():
    scene = spot_scene(cutoff=30.0, exponent=0.0)
    mat = material(diffuse=(1.0, 1.0, 1.0))
    x = 2.0 * math.tan(math.radians(29.0))
    np.testing.assert_allclose(shade1(scene, None, (x, 0.0, 0.0), UP, mat),
                               [math.cos(math.radians(29.0))] * 3, atol=1e-15)


def test_attenuation_scales_ambient_diffuse_and_specular():
    k = (0.5, 0.25, 0.125)
    scene = make_scene([{"type": "point", "position": [0.0, 3.0, 0.0], "attenuation": list(k),
                         "ambient": [0.4, 0.4, 0.4], "diffuse": [0.6, 0.6, 0.6], "specular": [1, 1, 1]}],
                       eye=(0.0, 5.0, 0.0), material={"ambient": [1, 1, 1], "diffuse": [1, 1, 1],
                                                      "specular": [1, 1, 1]})
    assert Effect.ATTENUATION in scene.effects
    att = 1.0 / (k[0] + k[1] * 3.0 + k[2] * 9.0)
    mat = material(ambient=(1.0, 0.0, 0.0), diffuse=(0.0, 1.0, 0.0), specular=(0.0, 0.0, 0.5), shininess=7.0)
    np.testing.assert_allclose(shade1(scene, BLINN, ORIGIN, UP, mat), [0.4 * att, 0.6 * att, 0.5 * att],
                               atol=1e-15)


def test_a_directional_light_is_not_attenuated():
    scene = make_scene([{"type": "directional", "to_light": [0, 1, 0], "specular": [0, 0, 0]},
                        {"type": "point", "position": [0.0, 3.0, 0.0], "attenuation": [0.0, 0.0, 1.0],
                         "diffuse": [0, 0, 0], "specular": [0, 0, 0], "ambient": [0.9, 0.9, 0.9]}],
                       material={"ambient": [1, 1, 1], "diffuse": [1, 1, 1]})
    out = shade1(scene, None, ORIGIN, UP, material(ambient=(0.9, 0.9, 0.9), diffuse=(0.5, 0.5, 0.5)))
    np.testing.assert_allclose(out, [0.5 + 0.81 / 9.0] * 3, atol=1e-15)


# --- effects, lights, numerics -------------------------------------------------------------------------------

def test_only_the_scenes_effects_are_computed():
    lights = [{"type": "directional", "to_light": [0, 1, 0], "ambient": [0.5, 0.5, 0.5]},
              {"type": "directional", "to_light": [1, 1, 0], "diffuse": [0.25, 0.25, 0.25], "specular": [0, 0, 0]}]
    mat = material(ambient=(0.2, 0.2, 0.2), diffuse=(0.4, 0.4, 0.4), specular=(0.3, 0.3, 0.3), shininess=0.0)
    full = make_scene(lights, material={"ambient": [1, 1, 1], "diffuse": [1, 1, 1], "specular": [1, 1, 1]})
    assert Effect.MULTIPLE_LIGHTS in full.effects
    np.testing.assert_allclose(shade1(full, None, ORIGIN, UP, mat),
                               [0.2 * 0.5 + 0.4 * (1 + 0.25 * SQ2) + 0.3] * 3, atol=1e-15)
    diffuse_only = make_scene(lights, effects=["diffuse", "multiple_lights"])
    np.testing.assert_allclose(shade1(diffuse_only, None, ORIGIN, UP, mat), [0.4 * (1 + 0.25 * SQ2)] * 3,
                               atol=1e-15)
    first_light_only = make_scene(lights, effects=["ambient", "diffuse"])  # no multiple_lights: light 0 only
    np.testing.assert_allclose(shade1(first_light_only, None, ORIGIN, UP, mat), [0.2 * 0.5 + 0.4] * 3,
                               atol=1e-15)


def test_no_lights_is_global_ambient():
    scene = make_scene([], global_ambient=(0.5, 0.25, 0.125), material={"ambient": [1, 1, 1]})
    out = shade1(scene, None, ORIGIN, UP, material(ambient=(1.0, 1.0, 0.5)))
    np.testing.assert_allclose(out, [0.5, 0.25, 0.0625], atol=0)


def test_normalize_is_stable_for_huge_tiny_and_zero_vectors():
    v = np.array([[3e200, 4e200, 0.0], [3e-200, 0.0, 4e-200], [0.0, 0.0, 0.0], [np.nan, 1.0, 0.0]])
    with np.errstate(all="ignore"):
        naive = v / np.sqrt(np.sum(v * v, axis=1, keepdims=True))
    assert not np.isfinite(naive[:2]).all()  # the naive form overflows / underflows
    out = oracle.normalize(v)
    np.testing.assert_allclose(out[:2], [[0.6, 0.8, 0.0], [0.6, 0.0, 0.8]], atol=1e-15)
    np.testing.assert_array_equal(out[2:], 0.0)
    np.testing.assert_allclose(oracle.length(v[:3]), [5e200, 5e-200, 0.0], rtol=1e-15)


def test_a_point_light_almost_on_the_surface_stays_finite():
    scene = make_scene([{"type": "point", "position": [1e-170, 1e-170, 0.0], "attenuation": [0.0, 0.0, 1.0]}],
                       material={"ambient": [1, 1, 1], "diffuse": [1, 1, 1], "specular": [1, 1, 1]})
    out = shade1(scene, BLINN, ORIGIN, UP, material(diffuse=(0.5, 0.5, 0.5), specular=(0.5, 0.5, 0.5)))
    np.testing.assert_array_equal(out, [1.0, 1.0, 1.0])  # attenuation 1 / max(d^2, 1e-30), clamped


def test_shade_is_vectorised():
    scene = spot_scene()
    P = np.array([[2.0 * math.tan(math.radians(a)), 0.0, 0.0] for a in (0.0, 10.0, 20.0, 29.0, 31.0, 60.0)])
    N = np.tile(UP, (len(P), 1))
    mat = material(ambient=(0.4, 0.4, 0.4), diffuse=(0.5, 0.5, 0.5))
    out = oracle.shade(scene, None, P, N, mat)
    one_by_one = np.array([shade1(scene, None, p, n, mat) for p, n in zip(P, N, strict=True)])
    np.testing.assert_array_equal(out, one_by_one)


def test_margin_marks_comparisons_near_their_threshold():
    scene = spot_scene(cutoff=30.0, exponent=0.0)
    mat = material(diffuse=(1.0, 1.0, 1.0))
    angles = [30.0 - 1e-8, 30.0 + 1e-8, 29.0, 31.0]
    P = np.array([[2.0 * math.tan(math.radians(a)), 0.0, 0.0] for a in angles])
    colour, amount = oracle.shade_with_margin(scene, None, P, np.tile(UP, (4, 1)), mat)
    cos30 = math.cos(math.radians(30.0))
    np.testing.assert_allclose(amount[:2], [cos30, cos30], atol=1e-6)  # flipping the cone test: cos30 more or less
    np.testing.assert_array_equal(amount[2:], 0.0)
    assert colour[0, 0] > 0.8 and colour[1, 0] == 0.0


# --- ray-cast spheres ----------------------------------------------------------------------------------------

def sphere_scene(transform=None, normals="smooth"):
    obj = {"mesh": {"kind": "sphere", "normals": normals},
           "material": {"ambient": [0.1, 0.1, 0.1], "diffuse": [0.8, 0.6, 0.4], "specular": [0.5, 0.5, 0.5]}}
    if transform:
        obj["transform"] = transform
    return parse_scene({"name": "ball", "image": {"width": 65, "height": 65},
                        "camera": {"eye": [0.0, 0.0, 5.0], "fov_y_deg": 30.0},
                        "lights": [{"type": "directional", "to_light": [0.3, 0.5, 1.0],
                                    "ambient": [0.2, 0.2, 0.2]}], "objects": [obj]})


def test_raycast_sphere_centre_pixel_and_area():
    scene = sphere_scene()
    frame = oracle.raycast_spheres(scene, BLINN)
    assert frame.colour.shape == (65, 65, 3) and frame.coverage.shape == (65, 65)
    # the centre pixel's ray is the optical axis: it hits (0, 0, 1) with normal (0, 0, 1)
    expected = oracle.shade(scene, BLINN, np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 1.0]]),
                            scene.objects[0].material)[0]
    np.testing.assert_allclose(frame.colour[32, 32], expected, atol=1e-12)
    # the silhouette's angular radius is asin(1/5): projected radius in pixels
    radius = math.tan(math.asin(0.2)) / math.tan(math.radians(15.0)) * 32.5
    assert abs(frame.coverage.sum() / (math.pi * radius ** 2) - 1.0) < 0.03
    assert not frame.undecided.any()
    assert np.isfinite(frame.colour).all() and (frame.colour[~frame.coverage] == 0).all()


def test_raycast_uses_the_normal_matrix_for_scaled_spheres():
    # an ellipsoid flattened along z, seen head on: the centre pixel still has the normal (0, 0, 1) at
    # z = 0.25, but points off the centre tilt faster than on a sphere
    scene = sphere_scene({"scale": [1.0, 1.0, 0.25]})
    frame = oracle.raycast_spheres(scene, BLINN)
    mat = scene.objects[0].material
    expected = oracle.shade(scene, BLINN, np.array([[0.0, 0.0, 0.25]]), np.array([[0.0, 0.0, 1.0]]), mat)[0]
    np.testing.assert_allclose(frame.colour[32, 32], expected, atol=1e-12)
    # rotated about its axis of symmetry: the same image
    rotated = oracle.raycast_spheres(sphere_scene({"scale": [1.0, 1.0, 0.25], "rotate_deg": [0, 0, 40]}), BLINN)
    np.testing.assert_allclose(rotated.colour, frame.colour, atol=1e-12)


@pytest.mark.parametrize("obj", [{"mesh": {"kind": "pawn"}}, {"mesh": {"kind": "sphere", "normals": "faceted"}}])
def test_raycast_rejects_other_meshes(obj):
    scene = parse_scene({"name": "x", "objects": [{"mesh": {"kind": "sphere"}}, obj]})
    with pytest.raises(ValueError, match="raycast_spheres"):
        oracle.raycast_spheres(scene)


# --- the pixel probe ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("scene_name", ["per-pixel-pawns", "specular-spheres", "flat-spheres", "spot-light-pawns",
                                        "multiple-lights"])
def test_the_probe_finds_the_surface_the_rasteriser_draws_and_lights_it_as_the_oracle(renderer, scene_name):
    """The probe casts a ray at a pixel centre against the scene's triangles (no GL); its colour is the oracle
    image's at that pixel for every shading model -- the same geometry as the G-buffer pass."""
    from grader.spec.scene import resolve_scene

    scene = resolve_scene(scene_name)
    image = oracle.render(renderer, scene)
    ys, xs = np.nonzero(image.coverage & ~image.undecided)
    picks = np.random.default_rng(3).choice(xs.size, 60, replace=False)
    for i in picks:
        p = oracle.probe(scene, None, int(xs[i]), int(ys[i]))
        assert p is not None
        assert np.abs(np.array(p["colour"]) - image.colour[ys[i], xs[i]]).max() < 1e-4, (xs[i], ys[i])
        assert p["pixel"] == [int(xs[i]), int(ys[i])] and abs(sum(p["barycentric"]) - 1) < 1e-12
    ys0, xs0 = np.nonzero(~image.coverage)
    assert oracle.probe(scene, None, int(xs0[0]), int(ys0[0])) is None
    with pytest.raises(ValueError, match="outside"):
        oracle.probe(scene, None, scene.image.width, 0)


@pytest.mark.parametrize("scene_name, conventions", [
    ("backlit-spheres", {"specular_gating": "none"}), ("spot-smooth-pawns", {"spot_edge": "smooth"}),
    ("two-sided-planes", {"two_sided": True}), ("point-light-side", {"two_sided": True, "specular_gating": "none"})])
def test_the_probe_lights_by_the_assignments_conventions(renderer, scene_name, conventions):
    """Under a convention the probe's colour is still the oracle image's (ungated specular, a smooth spot edge,
    back faces lit with the flipped normal)."""
    from grader.spec.conventions import Conventions
    from grader.spec.scene import resolve_scene

    scene = resolve_scene(scene_name)
    model = scene.default_model.model_copy(update={"conventions": Conventions(**conventions)})
    image = oracle.render(renderer, scene, model)
    lecture = oracle.render(renderer, scene)
    decided = image.coverage & ~image.undecided & ~lecture.undecided
    changed = decided & (np.abs(image.colour - lecture.colour).max(axis=-1) > 1e-3)  # where the convention shows
    assert changed.sum() >= 20
    rng = np.random.default_rng(5)
    for mask in (decided, changed):
        ys, xs = np.nonzero(mask)
        picks = rng.choice(xs.size, 20, replace=False)
        for x, y in zip(xs[picks], ys[picks], strict=True):
            p = oracle.probe(scene, model, int(x), int(y))
            assert p is not None
            assert np.abs(np.array(p["colour"]) - image.colour[y, x]).max() < 1e-4, (x, y, p["colour"])
            if p["shading"] != "gouraud":  # the per-light quantities shown add up to that colour too
                assert np.abs(np.clip(p["unclamped"], 0, 1) - p["colour"]).max() < 1e-6, (x, y, p["lights"])


def test_point_quantities_follow_the_lecture_and_add_up_to_the_colour():
    from grader.spec.scene import resolve_scene

    scene = resolve_scene("multiple-lights")  # directional, point (attenuated) and spot lights, Blinn-Phong
    material = scene.objects[1].material
    P, N = np.array([0.3, 0.5, 0.8]), oracle.normalize(np.array([0.2, 0.9, 0.4]))
    q = oracle.point_quantities(scene, None, P, N, material)
    assert len(q["lights"]) == 3
    total = np.array(q["terms"]["ambient"])
    for light in q["lights"]:
        L = np.array(light["L"])
        assert light["N_dot_L"] == pytest.approx(float(N @ L))
        H = oracle.normalize(L + np.array(q["V"]))
        assert light["H"] == pytest.approx(list(H)) and light["cos_beta"] == pytest.approx(float(N @ H))
        if light["lit"]:
            assert light["specular_factor"] == pytest.approx(max(light["cos_beta"], 0.0) ** material.shininess)
        total += np.array(light["diffuse"]) + np.array(light["specular"])
    kinds = [light["type"] for light in q["lights"]]
    assert kinds == ["directional", "point", "spot"]
    assert q["lights"][0]["attenuation"] == 1.0 and q["lights"][1]["attenuation"] < 1.0
    assert "spot_cos" in q["lights"][2] and "spot_cos" not in q["lights"][1]
    assert np.allclose(total, q["unclamped"])
    assert np.allclose(np.clip(total, 0, 1), q["colour"])
    assert np.allclose(q["colour"], oracle.shade(scene, None, P[None], N[None], material)[0])
