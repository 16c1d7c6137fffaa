"""Offscreen float framebuffers: out-of-range values, NaN and Inf survive readback; coverage comes from depth."""

from __future__ import annotations

import numpy as np

from grader.engine.render import Frame, Renderer
from grader.spec.scene import builtin_scene_paths, load_scene, parse_scene

QUAD_VS = """#version 430 core
layout(location = 0) in vec3 position;
void main() { gl_Position = vec4(position.xz * 0.5, 0.0, 1.0); }
"""
VALUES_FS = """#version 430 core
uniform float u_zero;
layout(location = 0) out vec4 final_color;
void main() {
    float nan = u_zero / u_zero;
    float inf = 1.0 / u_zero;
    final_color = gl_FragCoord.x < 8.0 ? vec4(2.5, -1.0, nan, 0.0) : vec4(inf, 0.25, 0.5, 0.0);
}
"""


def _square_scene():
    return parse_scene({"name": "square", "image": {"width": 16, "height": 16},
                        "objects": [{"mesh": {"kind": "plane", "size": 2.0}, "transform": {"rotate_deg": [90, 0, 0]}}]})


def test_float_framebuffer_keeps_what_the_shader_wrote(gl, renderer: Renderer):
    program = gl.program(vertex_shader=QUAD_VS, fragment_shader=VALUES_FS)
    program["u_zero"].value = 0.0
    scene = _square_scene()
    with renderer.target((16, 16)) as read:
        renderer.draw_objects(scene, program, lambda *a: None, attributes=("position", "normal"))
        (colour,), coverage = read()
    program.release()
    assert colour.dtype == np.float32 and colour.shape == (16, 16, 4)
    assert coverage[4:12, 4:12].all() and not coverage[:3].any()
    left, right = colour[8, 5], colour[8, 10]
    assert left[0] == 2.5 and left[1] == -1.0 and np.isnan(left[2])
    assert np.isposinf(right[0]) and right[1] == 0.25
    # alpha 0 written by the shader does not hide the geometry: coverage is from depth
    assert colour[8, 5, 3] == 0.0 and coverage[8, 5]


def test_rows_are_top_first(renderer: Renderer):
    scene = parse_scene({"name": "top", "image": {"width": 32, "height": 32}, "global_ambient": [1, 1, 1],
                         "camera": {"eye": [0, 0, 5]},
                         "objects": [{"mesh": {"kind": "sphere", "stacks": 8, "slices": 8},
                                      "transform": {"translate": [0, 1.2, 0], "scale": 0.5}}]})
    frame = renderer.render_reference(scene)
    rows = np.nonzero(frame.coverage.any(axis=1))[0]
    assert rows.max() < 16  # the sphere is above the centre, so in the upper half of the array


def test_multisampling_smooths_silhouettes_only(renderer: Renderer):
    scene = load_scene(builtin_scene_paths()["ambient-spheres"])
    plain = renderer.render_reference(scene, samples=0)
    msaa = renderer.render_reference(scene, samples=4)
    assert np.isfinite(msaa.colour).all()
    inside = plain.coverage & msaa.coverage
    # ambient spheres are flat discs of colour: interior pixels agree, edges get intermediate values
    interior = inside.copy()
    interior[1:-1, 1:-1] &= plain.coverage[:-2, 1:-1] & plain.coverage[2:, 1:-1]
    interior[1:-1, 1:-1] &= plain.coverage[1:-1, :-2] & plain.coverage[1:-1, 2:]
    assert np.abs(plain.rgb[interior] - msaa.rgb[interior]).max() < 1e-5
    red = plain.rgb[..., 0][interior].max()
    edge_values = msaa.rgb[..., 0][msaa.coverage & ~interior]
    assert ((edge_values > 0.05 * red) & (edge_values < 0.95 * red)).any()


def test_renderer_releases_what_it_made(ctx):
    r = Renderer(ctx)
    r.render_reference(load_scene(builtin_scene_paths()["coarse-sphere"]))
    assert r.programs.compiles == 1 and r._buffers
    r.release()
    assert not r._buffers and r.programs.compiles == 1 and not r.programs._programs
    assert ctx.error == "GL_NO_ERROR"


def test_frame_rgb_is_a_view():
    frame = Frame(np.zeros((2, 2, 4), np.float32), np.ones((2, 2), bool))
    assert frame.rgb.shape == (2, 2, 3)


def test_framebuffers_are_reused_and_renders_repeat_exactly(ctx):
    scene = load_scene(builtin_scene_paths()["coarse-sphere"])
    with Renderer(ctx) as r:
        first = r.render_reference(scene)
        assert len(r._targets) == 1
        again = r.render_reference(scene)
        assert len(r._targets) == 1  # the same framebuffer, cleared in between
        np.testing.assert_array_equal(first.colour, again.colour)
        np.testing.assert_array_equal(first.coverage, again.coverage)
        size = (scene.image.width, scene.image.height)
        with r.target(size) as outer:  # the same key nested: the inner call gets its own framebuffer
            inner_frame = r.render_reference(scene)
            (colour,), coverage = outer()
        assert not coverage.any() and not colour.any()  # the outer target was not drawn into
        np.testing.assert_array_equal(inner_frame.colour, first.colour)
        assert len(r._targets) == 1
        for k in range(12):  # bounded: the least recently used go
            r.render_reference(scene, size=(20 + k, 20))
        assert len(r._targets) == 8
    assert ctx.error == "GL_NO_ERROR"


def test_eight_bit_colour_is_the_float_image_quantised(ctx):
    scene = load_scene(builtin_scene_paths()["specular-spheres"])
    with Renderer(ctx) as f4, Renderer(ctx, colour_dtype="f1") as f1:
        exact, quantised = f4.render_reference(scene), f1.render_reference(scene)
        assert f1.settings == (0, "f1") != f4.settings
    assert quantised.colour.dtype == np.float32
    np.testing.assert_array_equal(quantised.coverage, exact.coverage)
    steps = quantised.rgb * 255.0
    np.testing.assert_allclose(steps, np.rint(steps), atol=1e-4)  # k / 255
    assert np.abs(quantised.rgb - np.clip(exact.rgb, 0, 1)).max() <= 0.5 / 255 + 1e-6
    try:
        Renderer(ctx, colour_dtype="f2")
    except ValueError as err:
        assert "colour_dtype" in str(err)
    else:
        raise AssertionError("an unknown colour format must be refused")


def test_samples_beyond_the_msaa_maximum_are_supersampled(ctx):
    from grader.engine.render import sampling

    assert sampling(0, 4) == (0, 1) and sampling(1, 4) == (0, 1) and sampling(4, 4) == (4, 1)
    assert sampling(16, 4) == (4, 2) and sampling(8, 4) == (2, 2) and sampling(9, 4) == (0, 3)
    try:
        sampling(7, 4)
    except ValueError as err:
        assert "7 samples" in str(err)
    else:
        raise AssertionError("7 samples cannot be made from 4x MSAA and supersampling")
    scene = load_scene(builtin_scene_paths()["ambient-spheres"])
    with Renderer(ctx) as r:
        one, four, sixteen = (r.render_reference(scene, samples=n) for n in (0, 4, 16))
    assert sixteen.colour.shape == four.colour.shape and np.isfinite(sixteen.colour).all()
    interior = one.coverage.copy()
    interior[1:-1, 1:-1] &= one.coverage[:-2, 1:-1] & one.coverage[2:, 1:-1] & one.coverage[1:-1, :-2] \
        & one.coverage[1:-1, 2:]
    assert np.abs(four.rgb[interior] - sixteen.rgb[interior]).max() < 1e-5  # flat colour inside
    assert not np.array_equal(four.rgb, sixteen.rgb)  # edges are resolved more finely
