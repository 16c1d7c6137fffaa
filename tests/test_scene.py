"""Scene files: validation errors name the file and field; effects are derived from contents or declared."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grader.core.errors import SceneError
from grader.spec.scene import (
    Effect,
    LightingModel,
    all_models,
    builtin_scene_paths,
    load_scene,
    parse_scene,
    resolve_scene,
)

SPHERE = {"mesh": {"kind": "sphere"}}
SUN = {"type": "directional", "to_light": [0, 0, 1]}


def scene(**kw):
    return parse_scene({"name": "t", "objects": [SPHERE], **kw}, source="t.toml")


def test_every_builtin_scene_loads():
    paths = builtin_scene_paths()
    assert len([n for n in paths if not n.startswith("hard/")]) >= 13
    for name, path in paths.items():
        s = load_scene(path)
        assert s.objects and s.description, name


@pytest.mark.parametrize("data, field, words", [
    ({"objects": [{"mesh": {"kind": "sphere", "stakcs": 3}}]}, "objects[0].mesh.stakcs", "Extra inputs"),
    ({"objects": [{"mesh": {"kind": "sphere"}, "material": {"shininess": -1}}]}, "objects[0].material.shininess",
     "greater than or equal to 0"),
    ({"objects": [SPHERE], "lights": [{"type": "spot", "position": [0, 0, 1]}]}, "lights[0]", "spot_direction"),
    ({"objects": [SPHERE], "lights": [{"type": "directional"}]}, "lights[0]", "to_light"),
    ({"objects": [SPHERE], "camera": {"near": 2, "far": 1}}, "camera", "far"),
    ({"objects": [SPHERE], "lights": [{**SUN, "to_light": [0, 0, 0]}]}, "lights[0].to_light", "zero vector"),
    ({"objects": [SPHERE], "lights": [{"type": "spot", "position": [0, 0, 1], "spot_direction": [0.0, -0.0, 0],
                                       "spot_cutoff_deg": 20}]}, "lights[0].spot_direction", "zero vector"),
    ({"objects": [{"mesh": {"kind": "cone"}}]}, "objects[0].mesh", "kind"),
    ({"objects": [{"mesh": {"kind": "sphere"}, "transform": {"scale": [1, 0, 1]}}]}, "objects[0].transform.scale",
     "non-zero"),
    ({"objects": [SPHERE], "lights": [{**SUN, "spot_cutoff_deg": 120}]}, "lights[0].spot_cutoff_deg", "90"),
    # the inner cone of a smooth spot edge lies inside the outer one, and only spots have one
    ({"objects": [SPHERE], "lights": [{"type": "spot", "position": [0, 0, 1], "spot_direction": [0, 0, -1],
                                       "spot_cutoff_deg": 20, "spot_inner_deg": 20}]}, "lights[0]",
     "spot_inner_deg (20) must be less than spot_cutoff_deg (20)"),
    ({"objects": [SPHERE], "lights": [{"type": "spot", "position": [0, 0, 1], "spot_direction": [0, 0, -1],
                                       "spot_cutoff_deg": 20, "spot_inner_deg": -1}]}, "lights[0].spot_inner_deg",
     "greater than or equal to 0"),
    ({"objects": [SPHERE], "lights": [{"type": "point", "position": [0, 0, 1], "spot_inner_deg": 10}]}, "lights[0]",
     "no spot parameters"),
    ({"objects": [SPHERE], "colour": 1}, "colour", "Extra inputs"),
    ({"objects": []}, "objects", "at least 1"),
    # what the shaders get as float32 must be a finite float32: TOML writes inf and nan, 1e39 overflows to inf
    ({"objects": [SPHERE], "lights": [{**SUN, "to_light": [math.inf, 0, 1]}]}, "lights[0].to_light[0]", "finite"),
    ({"objects": [SPHERE], "lights": [{**SUN, "to_light": [math.nan, 0, 1]}]}, "lights[0].to_light[0]", "finite"),
    ({"objects": [SPHERE], "lights": [{"type": "point", "position": [0, 1e39, 0]}]}, "lights[0].position[1]",
     "float32 range"),
    ({"objects": [SPHERE], "camera": {"far": 1e39}}, "camera.far", "float32 range"),
    ({"objects": [{"mesh": {"kind": "sphere"}, "transform": {"translate": [0, 0, -math.inf]}}]},
     "objects[0].transform.translate[2]", "finite"),
    ({"objects": [{"mesh": {"kind": "sphere"}, "material": {"diffuse": [1, math.nan, 1]}}]},
     "objects[0].material.diffuse[1]", "finite"),
    ({"objects": [{"mesh": {"kind": "inline", "positions": [[0, 0, 0], [1, 0, 0], [0, 4e38, 0]],
                            "normals": [[0, 0, 1]] * 3, "indices": [[0, 1, 2]]}}]},
     "objects[0].mesh.positions[2][1]", "float32 range"),
])
def test_bad_scene_names_file_and_field(data, field, words):
    with pytest.raises(SceneError) as err:
        parse_scene({"name": "t", **data}, source="bad.toml")
    assert err.value.file == "bad.toml"
    assert err.value.field == field
    assert words in str(err.value)
    assert str(err.value).startswith(f"bad.toml: {field}: ")


def test_directions_are_unit_vectors_whatever_the_file_writes():
    """to_light and spot_direction reach everything downstream normalised (in float64, without under- or
    overflow for tiny or huge components); positions are left as written."""
    s = scene(lights=[{**SUN, "to_light": [0, 3, 4]},
                      {"type": "spot", "position": [0, 2, 0], "spot_direction": [0, -1, -0.45], "spot_cutoff_deg": 30},
                      {**SUN, "to_light": [1e-30, 0, -1e-30]},
                      {**SUN, "to_light": [3e38, 3e38, 0]}])
    assert s.lights[0].to_light == pytest.approx((0, 0.6, 0.8), abs=1e-15)
    assert s.lights[0].position_w == pytest.approx((0, 0.6, 0.8, 0.0), abs=1e-15)
    assert s.lights[1].spot_direction == pytest.approx(np.array([0, -1, -0.45]) / math.hypot(1, 0.45), abs=1e-15)
    assert s.lights[1].position == (0, 2, 0)
    assert s.lights[2].to_light == pytest.approx((math.sqrt(0.5), 0, -math.sqrt(0.5)), abs=1e-15)
    assert s.lights[3].to_light == pytest.approx((math.sqrt(0.5), math.sqrt(0.5), 0), abs=1e-15)
    for light in s.lights:
        d = light.to_light or light.spot_direction
        assert abs(math.fsum(c * c for c in d) - 1.0) < 1e-15
    for name, path in builtin_scene_paths().items():
        for light in load_scene(path).lights:
            for d in (light.to_light, light.spot_direction):
                assert d is None or abs(np.linalg.norm(d) - 1.0) < 1e-15, name


def test_bad_toml_reports_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\n[camera\n')
    with pytest.raises(SceneError) as err:
        load_scene(path)
    assert err.value.file == str(path) and err.value.line == 2


def test_unknown_scene_lists_builtins():
    with pytest.raises(SceneError, match="ambient-spheres"):
        resolve_scene("no-such-scene")


def test_effects_derived_from_contents():
    assert scene(lights=[SUN]).effects == {Effect.DIFFUSE}
    lit = scene(lights=[{**SUN, "ambient": [0.1] * 3}], objects=[
        {**SPHERE, "material": {"specular": [1, 1, 1]}}])
    assert lit.effects == {Effect.AMBIENT, Effect.DIFFUSE, Effect.SPECULAR}
    spot = scene(lights=[{"type": "spot", "position": [0, 0, 3], "spot_direction": [0, 0, -1],
                          "spot_cutoff_deg": 30, "attenuation": [1, 0.1, 0]}, SUN])
    assert {Effect.SPOT, Effect.POSITIONAL, Effect.ATTENUATION, Effect.MULTIPLE_LIGHTS} <= spot.effects
    assert scene(lights=[SUN], effects=["ambient"]).effects == {Effect.AMBIENT}


def test_light_conventions():
    spot = scene(lights=[{"type": "spot", "position": [1, 2, 3], "spot_direction": [0, 0, -1],
                          "spot_cutoff_deg": 60}]).lights[0]
    assert spot.position_w == (1, 2, 3, 1.0)
    assert math.isclose(spot.spot_cos_cutoff, 0.5)
    sun = scene(lights=[SUN]).lights[0]
    assert sun.position_w == (0, 0, 1, 0.0) and sun.spot_cos_cutoff == -1.0


def test_transform_order_scale_then_rotate_then_translate():
    s = scene(objects=[{**SPHERE, "transform": {"translate": [1, 0, 0], "rotate_deg": [0, 0, 90],
                                                  "scale": [2, 1, 1]}}])
    m = s.objects[0].transform.matrix()
    np.testing.assert_allclose(m @ [1, 0, 0, 1], [1, 2, 0, 1], atol=1e-12)


def test_camera_matrices_map_target_to_centre():
    s = scene()
    clip = s.camera.projection_matrix(1.0) @ s.camera.view_matrix() @ [0, 0, 0, 1]
    np.testing.assert_allclose(clip[:2] / clip[3], [0, 0], atol=1e-12)


def test_models():
    assert str(LightingModel.parse("gouraud/phong")) == "gouraud/phong"
    assert str(LightingModel.parse("flat")) == "flat/blinn-phong"
    with pytest.raises(SceneError, match="unknown lighting model"):
        LightingModel.parse("toon")
    assert len(all_models(frozenset())) == 3
    assert len(all_models(frozenset({Effect.SPECULAR}))) == 6
