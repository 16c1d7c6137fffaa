"""Interface profiles: std140 packing proven by reading every field back through a shader, programs in
four styles (pv227 blocks, eye-space uniforms, GLSL Cookbook, LearnOpenGL) rendering the same images, and
every mismatch named."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import moderngl
import numpy as np
import pytest

from grader.core.errors import InputError
from grader.engine.compiler import compile_program
from grader.engine.geometry import object_geometry
from grader.interface import std140
from grader.interface.profiles import (
    PROFILES_DIR,
    VOCABULARY,
    ProfileError,
    builtin_profile_paths,
    load_profile,
    load_profile_file,
    parse_profile,
)
from grader.spec.scene import parse_scene, resolve_scene

ROOT = Path(__file__).resolve().parent.parent

# --------------------------------------------------------------------------- shaders, as students write them

PV227_BLOCKS = """
layout(std140, binding = 0) uniform CameraData {
    mat4 projection;
    mat4 projection_inv;
    mat4 view;
    mat4 view_inv;
    mat3 view_it;
    vec3 eye_position;
} camera;

struct PhongLight {
    vec4 position;
    vec3 ambient;
    vec3 diffuse;
    vec3 specular;
    vec3 spot_direction;
    float spot_exponent;
    float spot_cos_cutoff;
    float atten_constant;
    float atten_linear;
    float atten_quadratic;
};

layout(std140, binding = 1) uniform PhongLightsData {
    vec3 global_ambient_color;
    int lights_count;
    PhongLight lights[8];
};

layout(std140, binding = 2) uniform ModelData {
    mat4 model;
    mat4 model_inv;
    mat3 model_it;
} model_data;

layout(std140, binding = 3) uniform MaterialData {
    vec3 ambient;
    vec3 diffuse;
    float alpha;
    vec3 specular;
    float shininess;
} material;
"""

PV227_VS = "#version 430 core\n" + PV227_BLOCKS + """
layout(location = 0) in vec4 position;
layout(location = 1) in vec3 normal;

out vec3 P_ws;
out vec3 N_ws;

void main() {
    vec4 p = model_data.model * position;
    P_ws = p.xyz;
    N_ws = model_data.model_it * normal;
    gl_Position = camera.projection * camera.view * p;
}
"""

PV227_FS = "#version 430 core\n" + PV227_BLOCKS + """
in vec3 P_ws;
in vec3 N_ws;
layout(location = 0) out vec4 final_color;

void main() {
    vec3 N = normalize(N_ws);
    vec3 V = normalize(camera.eye_position - P_ws);
    vec3 ambient = global_ambient_color;
    vec3 diffuse = vec3(0.0);
    vec3 specular = vec3(0.0);
    for (int i = 0; i < lights_count; ++i) {
        vec3 to_light = lights[i].position.xyz - P_ws * lights[i].position.w;
        float d = length(to_light);
        vec3 L = to_light / d;
        float att = 1.0;
        if (lights[i].position.w != 0.0)
            att = 1.0 / (lights[i].atten_constant + lights[i].atten_linear * d + lights[i].atten_quadratic * d * d);
        ambient += att * lights[i].ambient;
        if (lights[i].spot_cos_cutoff > -1.0) {
            float c = dot(-L, normalize(lights[i].spot_direction));
            att *= c > lights[i].spot_cos_cutoff ? pow(c, lights[i].spot_exponent) : 0.0;
        }
        float NdotL = dot(N, L);
        if (NdotL > 0.0) {
            diffuse += att * NdotL * lights[i].diffuse;
            vec3 H = normalize(L + V);
            specular += att * pow(max(dot(N, H), 0.0), material.shininess) * lights[i].specular;
        }
    }
    vec3 colour = material.ambient * ambient + material.diffuse * diffuse + material.specular * specular;
    final_color = vec4(clamp(colour, 0.0, 1.0), material.alpha);
}
"""

UNIFORMS_VS = """#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
uniform mat4 u_model_view;
uniform mat4 u_projection;
uniform mat3 u_normal_matrix;
out vec3 P_es;
out vec3 N_es;
void main() {
    vec4 p = u_model_view * vec4(position, 1.0);
    P_es = p.xyz;
    N_es = u_normal_matrix * normal;
    gl_Position = u_projection * p;
}
"""

UNIFORMS_FS = """#version 330 core
struct Light {
    vec4 position;
    vec3 ambient;
    vec3 diffuse;
    vec3 specular;
    vec3 spot_direction;
    float spot_cos_cutoff;
    float spot_exponent;
    vec3 attenuation;
};
struct Material { vec3 ambient; vec3 diffuse; vec3 specular; float shininess; };
uniform vec3 u_global_ambient;
uniform int u_light_count;
uniform Light u_lights[8];
uniform Material u_material;
in vec3 P_es;
in vec3 N_es;
out vec4 frag_color;
void main() {
    vec3 N = normalize(N_es);
    vec3 V = normalize(-P_es);  // the eye is at the origin
    vec3 ambient = u_global_ambient;
    vec3 diffuse = vec3(0.0);
    vec3 specular = vec3(0.0);
    for (int i = 0; i < u_light_count; ++i) {
        vec3 to_light = u_lights[i].position.xyz - P_es * u_lights[i].position.w;
        float d = length(to_light);
        vec3 L = to_light / d;
        float att = 1.0;
        if (u_lights[i].position.w != 0.0)
            att = 1.0 / dot(u_lights[i].attenuation, vec3(1.0, d, d * d));
        ambient += att * u_lights[i].ambient;
        if (u_lights[i].spot_cos_cutoff > -1.0) {
            float c = dot(-L, normalize(u_lights[i].spot_direction));
            att *= c > u_lights[i].spot_cos_cutoff ? pow(c, u_lights[i].spot_exponent) : 0.0;
        }
        float NdotL = dot(N, L);
        if (NdotL > 0.0) {
            diffuse += att * NdotL * u_lights[i].diffuse;
            vec3 H = normalize(L + V);
            specular += att * pow(max(dot(N, H), 0.0), u_material.shininess) * u_lights[i].specular;
        }
    }
    vec3 colour = u_material.ambient * ambient + u_material.diffuse * diffuse + u_material.specular * specular;
    frag_color = vec4(clamp(colour, 0.0, 1.0), 1.0);
}
"""

# "Diffuse shading per fragment", OpenGL 4 Shading Language Cookbook style: eye space, one point light.
COOKBOOK_VS = """#version 430
layout (location = 0) in vec3 VertexPosition;
layout (location = 1) in vec3 VertexNormal;

out vec3 Position;
out vec3 Normal;

uniform mat4 ModelViewMatrix;
uniform mat3 NormalMatrix;
uniform mat4 ProjectionMatrix;
uniform mat4 MVP;

void main()
{
    Normal = normalize( NormalMatrix * VertexNormal );
    Position = ( ModelViewMatrix * vec4(VertexPosition, 1.0) ).xyz;
    gl_Position = MVP * vec4(VertexPosition, 1.0);
}
"""

COOKBOOK_FS = """#version 430
in vec3 Position;
in vec3 Normal;

uniform struct LightInfo {
    vec4 Position; // Light position in eye coords.
    vec3 La;       // Ambient light intensity
    vec3 Ld;       // Diffuse light intensity
} Light;

uniform struct MaterialInfo {
    vec3 Ka;       // Ambient reflectivity
    vec3 Kd;       // Diffuse reflectivity
} Material;

layout( location = 0 ) out vec4 FragColor;

vec3 diffuseModel( vec3 position, vec3 n )
{
    vec3 s = normalize( vec3(Light.Position) - position );
    float sDotN = max( dot(s, n), 0.0 );
    return Light.La * Material.Ka + Light.Ld * Material.Kd * sDotN;
}

void main() {
    FragColor = vec4( diffuseModel(Position, normalize(Normal)), 1.0 );
}
"""

# LearnOpenGL "Materials" (Lighting chapter), unmodified: world space, Phong.
LEARNOPENGL_VS = """#version 330 core
layout (location = 0) in vec3 aPos;
layout (location = 1) in vec3 aNormal;

out vec3 FragPos;
out vec3 Normal;

uniform mat4 model;
uniform mat4 view;
uniform mat4 projection;

void main()
{
    FragPos = vec3(model * vec4(aPos, 1.0));
    Normal = mat3(transpose(inverse(model))) * aNormal;

    gl_Position = projection * view * vec4(FragPos, 1.0);
}
"""

LEARNOPENGL_FS = """#version 330 core
out vec4 FragColor;

struct Material {
    vec3 ambient;
    vec3 diffuse;
    vec3 specular;
    float shininess;
};

struct Light {
    vec3 position;

    vec3 ambient;
    vec3 diffuse;
    vec3 specular;
};

in vec3 FragPos;
in vec3 Normal;

uniform vec3 viewPos;
uniform Material material;
uniform Light light;

void main()
{
    // ambient
    vec3 ambient = light.ambient * material.ambient;

    // diffuse
    vec3 norm = normalize(Normal);
    vec3 lightDir = normalize(light.position - FragPos);
    float diff = max(dot(norm, lightDir), 0.0);
    vec3 diffuse = light.diffuse * (diff * material.diffuse);

    // specular
    vec3 viewDir = normalize(viewPos - FragPos);
    vec3 reflectDir = reflect(-lightDir, norm);
    float spec = pow(max(dot(viewDir, reflectDir), 0.0), material.shininess);
    vec3 specular = light.specular * (spec * material.specular);

    vec3 result = ambient + diffuse + specular;
    FragColor = vec4(result, 1.0);
}
"""

# --------------------------------------------------------------------------- scenes

SPHERE = {"kind": "sphere", "stacks": 24, "slices": 48}

# One point light, ambient + diffuse, no specular: what all four styles compute alike. The camera is off
# axis and the pawn non-uniformly scaled and rotated, so any space mix-up shows.
DIFFUSE_SCENE = parse_scene({
    "name": "profiles-diffuse",
    "image": {"width": 160, "height": 120},
    "camera": {"eye": [2.0, 2.5, 6.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 40.0},
    "lights": [{"type": "point", "position": [2.5, 2.0, 3.0], "ambient": [0.1, 0.1, 0.1],
                "diffuse": [0.9, 0.85, 0.8], "specular": [0.0, 0.0, 0.0]}],
    "objects": [
        {"mesh": SPHERE, "transform": {"translate": [-1.3, 0.0, 0.0]},
         "material": {"ambient": [0.9, 0.2, 0.2], "diffuse": [0.9, 0.2, 0.2], "specular": [0, 0, 0]}},
        {"mesh": {"kind": "pawn", "tessellation": 24},
         "transform": {"translate": [1.2, -0.5, 0.0], "rotate_deg": [20.0, 30.0, 10.0], "scale": [0.8, 1.4, 0.6]},
         "material": {"ambient": [0.2, 0.4, 0.9], "diffuse": [0.2, 0.4, 0.9], "specular": [0, 0, 0]}},
    ],
}, source="test")

# Eight lights of every kind with distinct values (for the read-back) and a sheared model matrix.
EIGHT_LIGHTS = parse_scene({
    "name": "profiles-eight-lights",
    "image": {"width": 64, "height": 48},
    "camera": {"eye": [1.0, 2.0, 5.0], "target": [0.2, -0.1, 0.0], "fov_y_deg": 50.0, "near": 0.5, "far": 40.0},
    "global_ambient": [0.01, 0.02, 0.03],
    "lights": [
        {"type": ["directional", "point", "spot"][k % 3],
         **({"to_light": [1.0 + k, 2.0, -0.5 * k]} if k % 3 == 0 else {"position": [0.1 * k, 3.0 - k, 1.5 + k]}),
         "ambient": [0.01 * k, 0.02 * k, 0.03 * k], "diffuse": [0.1 + 0.1 * k, 0.2, 0.3],
         "specular": [0.4, 0.5 + 0.05 * k, 0.6],
         **({"spot_direction": [0.1 * k, -1.0, 0.2], "spot_cutoff_deg": 10.0 + 5 * k, "spot_exponent": 1.0 + k}
            if k % 3 == 2 else {}),
         **({"attenuation": [1.0 + k, 0.1 * k, 0.01 * k]} if k % 3 else {})}
        for k in range(8)],
    "objects": [{"mesh": SPHERE,
                 "transform": {"translate": [0.3, -0.2, 0.1], "rotate_deg": [10.0, 40.0, -25.0], "scale": [1.5, 0.5, 0.8]},
                 "material": {"ambient": [0.11, 0.12, 0.13], "diffuse": [0.21, 0.22, 0.23],
                              "specular": [0.31, 0.32, 0.33], "shininess": 42.0}}],
}, source="test")

MULTI = resolve_scene("multiple-lights")


def _program(ctx, vs, fs):
    program, _warnings = compile_program(ctx, vs, fs)
    return program


def _render(renderer, scene, profile_name, vs, fs):
    profile = load_profile(profile_name)
    program = _program(renderer.ctx, vs, fs)
    size = (scene.image.width, scene.image.height)
    try:
        with profile.binder(renderer.ctx, program, vertex_source=vs, fragment_source=fs) as binder:
            binder.bind_scene(scene, size)
            with renderer.target(size) as read:
                renderer.draw_objects(scene, program, binder, attributes=profile.attribute_names)
                (colour,), coverage = read()
    finally:
        program.release()
    return colour, coverage


# --------------------------------------------------------------------------- std140 on the CPU

def test_std140_offsets_of_the_pv227_blocks():
    p = load_profile("pv227")
    offsets = {b.name: {bl.leaf.path: bl.leaf.offset for bl in b.leaves} for b in p.blocks}
    assert offsets["CameraData"] == {"projection": 0, "projection_inv": 64, "view": 128, "view_inv": 192,
                                     "view_it": 256, "eye_position": 304}
    assert offsets["ModelData"] == {"model": 0, "model_inv": 64, "model_it": 128}
    assert offsets["MaterialData"] == {"ambient": 0, "diffuse": 16, "alpha": 28, "specular": 32, "shininess": 44}
    lights = offsets["PhongLightsData"]
    assert lights["global_ambient_color"] == 0 and lights["lights_count"] == 12
    light = {"position": 0, "ambient": 16, "diffuse": 32, "specular": 48, "spot_direction": 64,
             "spot_exponent": 76, "spot_cos_cutoff": 80, "atten_constant": 84, "atten_linear": 88,
             "atten_quadratic": 92}
    for i in range(8):  # struct array stride 96
        for name, off in light.items():
            assert lights[f"lights[{i}].{name}"] == 16 + 96 * i + off
    assert {b.name: (b.end, b.size) for b in p.blocks} == {
        "CameraData": (316, 320), "PhongLightsData": (784, 784), "ModelData": (176, 176), "MaterialData": (48, 48)}


def test_std140_rules():
    fields, end = std140.layout([("float", "a"), ("vec2", "b"), ("vec3", "c"), ("float", "d"), ("float[3]", "e"),
                                 ("mat2", "f"), ("S", "s"), ("float", "g")],
                                {"S": [("float", "x"), ("vec2", "y")]})
    assert [(f.name, f.offset) for f in fields] == [("a", 0), ("b", 8), ("c", 16), ("d", 28), ("e", 32),
                                                    ("f", 80), ("s", 112), ("g", 128)]
    assert end == 132
    leaf = {l.path: l for l in std140.leaves(fields)}
    assert leaf["e[0]"].array == 3 and leaf["e[0]"].array_stride == 16 and leaf["s.y"].offset == 120
    data = std140.pack(144, [(leaf["f"], [np.array([[1.0, 2.0], [3.0, 4.0]])]), (leaf["e[0]"], [5.0, 6.0, 7.0])])
    words = np.frombuffer(data, np.float32)
    assert list(words[20:28]) == [1, 3, 0, 0, 2, 4, 0, 0]  # columns, each padded to a vec4
    assert list(words[8:13:4]) == [5, 6] and words[16] == 7


# --------------------------------------------------------------------------- the read-back proof

def _readback_program(profile):
    """A pv227 program whose fragment shader copies every field of every block into an SSBO, in the
    profile's leaf order; returns (vs, fs, [(block, leaf path, glsl type, float count)])."""
    access = {"CameraData": "camera.", "PhongLightsData": "", "ModelData": "model_data.", "MaterialData": "material."}
    lines, layout, k = [], [], 0
    for block in profile.blocks:
        for bl in block.leaves:
            _, cols, rows = std140.BASIC_TYPES[bl.leaf.type]
            expr = access[block.name] + bl.leaf.path
            comps = ([f"{expr}[{c}][{r}]" for c in range(cols) for r in range(rows)] if cols > 1
                     else [expr] if rows == 1 else [f"{expr}[{r}]" for r in range(rows)])
            for comp in comps:
                lines.append(f"    v[{k}] = float({comp});")
                k += 1
            layout.append((block.name, bl.leaf.path, bl.leaf.type, len(comps)))
    vs = "#version 430 core\nlayout(location = 0) in vec4 position;\nlayout(location = 1) in vec3 normal;\n" \
         "out float n;\nvoid main() { n = normal.x; gl_Position = vec4(position.xy, 0.0, 1.0); }\n"
    fs = ("#version 430 core\n" + PV227_BLOCKS + f"layout(std430, binding = 6) buffer ReadBack {{ float v[{k}]; }};\n"
          "in float n;\nlayout(location = 0) out vec4 final_color;\nvoid main() {\n" + "\n".join(lines)
          + "\n    final_color = vec4(n);\n}\n")
    return vs, fs, layout, k


def test_std140_readback_every_field_of_every_block(gl, renderer):
    profile = load_profile("pv227")
    vs, fs, layout, count = _readback_program(profile)
    program = _program(gl, vs, fs)
    scene = EIGHT_LIGHTS
    obj = scene.objects[0]
    geometry = object_geometry(obj)
    out = gl.buffer(reserve=4 * count)
    vbo = gl.buffer(np.array([[-1, -1, 0, 3, -1, 0, -1, 3, 0], [0] * 9], "f4").tobytes())
    vao = gl.vertex_array(program, [(vbo, "3f", "position"), (vbo, "3f", "normal")])
    try:
        with profile.binder(gl, program, vertex_source=vs, fragment_source=fs) as binder:
            binder.bind_scene(scene, (64, 48))
            binder.bind_object(obj, geometry)
            out.bind_to_storage_buffer(6)
            with renderer.target((2, 2)):
                vao.render(moderngl.TRIANGLES, vertices=3)
                gl.memory_barrier()
                got = np.frombuffer(out.read(), np.float32)
            written = binder.block_values
    finally:
        vao.release(), vbo.release(), out.release(), program.release()

    at = 0
    for block, path, glsl_type, n in layout:
        (value,) = written[block][path]
        _, cols, rows = std140.BASIC_TYPES[glsl_type]
        expected = np.asarray(value, np.float64).reshape(rows, cols).T.ravel() if cols > 1 else \
            np.atleast_1d(np.asarray(value, np.float64))
        np.testing.assert_allclose(got[at:at + n], expected, rtol=1e-6, atol=1e-6, err_msg=f"{block}.{path}")
        at += n
    assert at == count == 300

    # ... and what the binder wrote is the scene's data
    w = {f"{b}.{p}": v[0] for b, d in written.items() for p, v in d.items()}
    view = scene.camera.view_matrix()
    np.testing.assert_allclose(w["CameraData.view"], view)
    np.testing.assert_allclose(w["CameraData.view_inv"] @ view, np.identity(4), atol=1e-12)
    np.testing.assert_allclose(w["CameraData.view_it"], np.linalg.inv(view[:3, :3]).T)
    np.testing.assert_allclose(w["CameraData.eye_position"], scene.camera.eye)
    np.testing.assert_allclose(w["CameraData.projection"], scene.camera.projection_matrix(64 / 48))
    np.testing.assert_allclose(w["ModelData.model"], geometry.model)
    np.testing.assert_allclose(w["ModelData.model_it"], geometry.model_it)
    assert w["PhongLightsData.lights_count"] == 8
    for i, light in enumerate(scene.lights):
        np.testing.assert_allclose(w[f"PhongLightsData.lights[{i}].position"], light.position_w)
        assert w[f"PhongLightsData.lights[{i}].spot_cos_cutoff"] == pytest.approx(light.spot_cos_cutoff)
        assert w[f"PhongLightsData.lights[{i}].atten_quadratic"] == light.attenuation[2]
    assert w["MaterialData.alpha"] == 1.0 and w["MaterialData.shininess"] == 42.0
    assert len({round(float(np.sum(v)), 6) for k, v in w.items() if "lights[" in k and "diffuse" in k}) == 8


def test_lights_past_the_scenes_are_dark_and_light_count_follows_the_reference(gl):
    scene = parse_scene({"name": "t", "effects": ["ambient", "diffuse"],  # declares no multiple_lights
                         "lights": [{"type": "directional", "to_light": [0, 0, 1]},
                                    {"type": "point", "position": [1, 2, 3]}],
                         "objects": [{"mesh": {"kind": "sphere"}}]}, source="t")
    profile = load_profile("pv227")
    program = _program(gl, PV227_VS, PV227_FS)
    try:
        with profile.binder(gl, program) as binder:
            binder.bind_scene(scene, (32, 32))
            w = binder.block_values["PhongLightsData"]
    finally:
        program.release()
    assert w["lights_count"] == [1]  # grader.spec.scene.active_light_count: the reference's rule
    np.testing.assert_allclose(w["lights[1].position"][0], (1, 2, 3, 1))  # every scene light is written
    for i in range(2, 8):
        assert np.all(np.asarray(w[f"lights[{i}].diffuse"][0]) == 0)
        assert w[f"lights[{i}].spot_cos_cutoff"] == [-1.0] and w[f"lights[{i}].atten_constant"] == [1.0]


# --------------------------------------------------------------------------- rendering through profiles

def test_pv227_and_uniforms_programs_render_the_same_multi_light_scene(renderer):
    a, cov_a = _render(renderer, MULTI, "pv227", PV227_VS, PV227_FS)
    b, cov_b = _render(renderer, MULTI, "uniforms", UNIFORMS_VS, UNIFORMS_FS)
    for colour, coverage in ((a, cov_a), (b, cov_b)):
        assert coverage.mean() > 0.5 and colour[..., :3][coverage].mean() > 0.05
    both = cov_a & cov_b
    assert (cov_a != cov_b).mean() < 0.002
    diff = np.abs(a[..., :3] - b[..., :3])[both]
    assert np.quantile(diff, 0.999) <= 1 / 255 and diff.mean() < 1e-4  # spot edges may flip a pixel
    # world-space pv227 data agrees with the reference renderer too
    ref = renderer.render_reference(MULTI, size=(MULTI.image.width, MULTI.image.height), samples=0)
    assert np.abs(ref.rgb - a[..., :3])[both & ref.coverage].mean() < 0.01


# The Cookbook normalises the normal per vertex too; with the pawn's non-uniform scale that changes the
# interpolated normal, so it is compared with a pv227 program that does the same.
PV227_VS_NORMALISED = PV227_VS.replace("N_ws = model_data.model_it * normal;",
                                       "N_ws = normalize(model_data.model_it * normal);")


@pytest.mark.parametrize("profile_name, vs, fs, pv227_vs", [
    ("examples/cookbook", COOKBOOK_VS, COOKBOOK_FS, PV227_VS_NORMALISED),
    ("examples/learnopengl", LEARNOPENGL_VS, LEARNOPENGL_FS, PV227_VS),
    ("uniforms", UNIFORMS_VS, UNIFORMS_FS, PV227_VS),
])
def test_custom_profiles_render_what_pv227_renders(renderer, profile_name, vs, fs, pv227_vs):
    assert PV227_VS_NORMALISED != PV227_VS
    want, want_cov = _render(renderer, DIFFUSE_SCENE, "pv227", pv227_vs, PV227_FS)
    got, got_cov = _render(renderer, DIFFUSE_SCENE, profile_name, vs, fs)
    assert want_cov.mean() > 0.1 and want[..., :3][want_cov].max() > 0.5
    assert (want_cov != got_cov).sum() <= 3  # MVP computed in float64 vs in the shader: a pixel may flip
    both = want_cov & got_cov
    assert np.abs(want[..., :3] - got[..., :3])[both].max() <= 1 / 255


def test_blocks_without_binding_qualifiers_get_the_profiles_bindings(renderer):
    strip = lambda s: re.sub(r"layout\(std140, binding = \d\)", "layout(std140)", s)  # noqa: E731
    want, _ = _render(renderer, DIFFUSE_SCENE, "pv227", PV227_VS, PV227_FS)
    got, _ = _render(renderer, DIFFUSE_SCENE, "pv227", strip(PV227_VS), strip(PV227_FS))
    np.testing.assert_array_equal(want, got)


def test_unused_uniforms_inputs_and_blocks_are_fine(gl):
    vs = "#version 330 core\nlayout(location = 0) in vec3 position;\nlayout(location = 1) in vec3 normal;\n" \
         "uniform mat4 u_model_view;\nuniform mat4 u_projection;\nuniform mat3 u_normal_matrix;\n" \
         "void main() { gl_Position = u_projection * u_model_view * vec4(position, 1.0); }\n"
    fs = "#version 330 core\nuniform vec3 u_global_ambient;\nout vec4 frag_color;\n" \
         "void main() { frag_color = vec4(u_global_ambient, 1.0); }\n"
    program = _program(gl, vs, fs)
    try:
        for sources in ({}, {"vertex_source": vs, "fragment_source": fs}):
            load_profile("uniforms").binder(gl, program, **sources).release()
    finally:
        program.release()


# --------------------------------------------------------------------------- mismatches, each named

def _problems(ctx, profile_name, vs, fs, *, sources=True):
    program = _program(ctx, vs, fs)
    try:
        kw = {"vertex_source": vs, "fragment_source": fs} if sources else {}
        with pytest.raises(ProfileError) as info:
            load_profile(profile_name).binder(ctx, program, **kw)
    finally:
        program.release()
    assert isinstance(info.value, InputError)
    return str(info.value), info.value.problems


def test_missing_attribute(gl):
    vs = PV227_VS.replace("in vec3 normal;", "in vec3 nrm;").replace("* normal;", "* nrm;")
    for sources in (True, False):
        text, problems = _problems(gl, "pv227", vs, PV227_FS, sources=sources)
        assert "no input 'normal'" in text and "layout(location = 1) in vec3 normal;" in text
        assert "'nrm'" in text


def test_attribute_of_the_wrong_type_or_location(gl):
    vs = PV227_VS.replace("layout(location = 0) in vec4 position;", "layout(location = 2) in vec2 position;") \
        .replace("model_data.model * position", "model_data.model * vec4(position, 0.0, 1.0)")
    text, problems = _problems(gl, "pv227", vs, PV227_FS)
    assert any("'position' is vec2" in p and "vec4" in p for p in problems)
    assert any("location 2" in p and "location 0" in p for p in problems)
    # a vec3 position is fed as well (GL supplies w = 1)
    vec3 = PV227_VS.replace("in vec4 position;", "in vec3 position;") \
        .replace("model_data.model * position", "model_data.model * vec4(position, 1.0)")
    program = _program(gl, vec3, PV227_FS)
    load_profile("pv227").binder(gl, program, vertex_source=vec3, fragment_source=PV227_FS).release()
    program.release()


def test_a_single_output_at_location_0_is_accepted_whatever_its_name_with_a_note(gl):
    for fs in (PV227_FS.replace("final_color", "out_colour"),  # layout(location = 0)
               PV227_FS.replace("final_color", "out_colour").replace("layout(location = 0) out", "out")):
        assert "out_colour" in fs
        program = _program(gl, PV227_VS, fs)
        try:
            with load_profile("pv227").binder(gl, program, vertex_source=PV227_VS, fragment_source=fs) as binder:
                (note,) = binder.notes
            assert "'out_colour'" in note and "'final_color'" in note and "location 0" in note
        finally:
            program.release()
    program = _program(gl, PV227_VS, PV227_FS)
    with load_profile("pv227").binder(gl, program, vertex_source=PV227_VS, fragment_source=PV227_FS) as binder:
        assert binder.notes == []
    program.release()


def test_missing_output(gl):
    fs = PV227_FS.replace("final_color", "out_colour").replace("location = 0) out", "location = 1) out")
    assert fs.count("location = 1) out") == 1
    text, _ = _problems(gl, "pv227", PV227_VS, fs)
    assert "no output 'final_color'" in text and "'out_colour'" in text
    two = PV227_FS.replace("final_color", "out_colour").replace(
        "void main", "layout(location = 1) out vec4 out_normal;\nvoid main").replace(
        "out_colour = ", "out_normal = vec4(0.0);\n    out_colour = ", 1)
    text, _ = _problems(gl, "pv227", PV227_VS, two)
    assert "no output 'final_color'" in text and "'out_colour'" in text and "'out_normal'" in text


def test_a_program_that_matches_another_builtin_profile_is_told_which(gl):
    from grader.interface.profiles import profiles_that_bind

    program = _program(gl, UNIFORMS_VS, UNIFORMS_FS)
    try:
        assert profiles_that_bind(gl, program, vertex_source=UNIFORMS_VS, fragment_source=UNIFORMS_FS,
                                  besides="pv227") == ["uniforms"]
        assert profiles_that_bind(gl, program, vertex_source=UNIFORMS_VS, fragment_source=UNIFORMS_FS,
                                  besides="uniforms") == []
    finally:
        program.release()


@pytest.mark.parametrize("name, offered, suggested", [
    ("lightDir", ["light.linear", "light.position", "pointLights[i].linear"], []),  # shares only "li..."
    ("light_dir", ["light.linear", "lightDir"], ["lightDir"]),  # case-insensitive
    ("u_modelview", ["u_model_view", "u_projection"], ["u_model_view"]),
    ("u_lights[0].positon", ["light.position", "u_lights[i].position", "u_material.shininess"],
     ["u_lights[i].position", "light.position"]),  # the member name decides, the whole name breaks the tie
    ("material.shiny", ["material.shininess"], []),
])
def test_did_you_mean_suggests_only_close_member_names(name, offered, suggested):
    from grader.interface.profiles import close_names

    assert close_names(name, offered) == suggested


def test_a_far_uniform_name_gets_no_suggestion(gl):
    vs = UNIFORMS_VS.replace("uniform mat4 u_projection;", "uniform mat4 u_projection;\nuniform vec3 lightDir;") \
        .replace("gl_Position = u_projection * p;", "gl_Position = u_projection * p + vec4(lightDir, 0.0);")
    _, problems = _problems(gl, "uniforms", vs, UNIFORMS_FS)
    assert "uniform 'lightDir' (vec3) is not in profile 'uniforms'" in problems  # no "did you mean" after it
    vs = vs.replace("lightDir", "u_light_count_")
    _, problems = _problems(gl, "uniforms", vs, UNIFORMS_FS)
    assert "uniform 'u_light_count_' (vec3) is not in profile 'uniforms' (did you mean 'u_light_count'?)" in problems


def test_missing_block(gl):
    vs, fs = (s.replace("uniform MaterialData", "uniform MaterialBlock") for s in (PV227_VS, PV227_FS))
    for sources in (True, False):
        text, problems = _problems(gl, "pv227", vs, fs, sources=sources)
        assert "no uniform block 'MaterialData'" in text and "uniform MaterialData {" in text
        assert "'MaterialBlock' is not in profile 'pv227'" in text


def test_missing_block_replaced_by_plain_uniforms(gl):
    vs, fs = (s.replace(PV227_BLOCKS, PV227_BLOCKS.split("layout(std140, binding = 3)")[0]
                        + "uniform struct { vec3 ambient; vec3 diffuse; float alpha; vec3 specular; "
                          "float shininess; } material;\n") for s in (PV227_VS, PV227_FS))
    text, problems = _problems(gl, "pv227", vs, fs)
    assert any("no uniform block 'MaterialData'" in p for p in problems)
    assert any("uniform 'material.diffuse' (vec3) is not in profile 'pv227'" in p for p in problems)


def test_wrong_block_layout_size(gl):
    vs, fs = (s.replace("    float alpha;\n    vec3 specular;\n", "    vec3 specular;\n    float alpha;\n")
              for s in (PV227_VS, PV227_FS))
    assert fs != PV227_FS
    text, _ = _problems(gl, "pv227", vs, fs)
    assert "uniform block 'MaterialData' is 64 bytes" in text and "std140 layout of the profile's block is 48" in text
    assert "vec3 diffuse; float alpha; vec3 specular; float shininess;" in text


def test_wrong_block_layout_same_size(gl):
    vs, fs = (s.replace("    vec3 ambient;\n    vec3 diffuse;\n    float alpha;",
                        "    vec3 diffuse;\n    vec3 ambient;\n    float alpha;") for s in (PV227_VS, PV227_FS))
    assert fs != PV227_FS
    text, _ = _problems(gl, "pv227", vs, fs)
    assert "'MaterialData' is laid out differently" in text and "'ambient' is at offset 16, not 0" in text


def test_wrong_block_binding(gl):
    vs = PV227_VS.replace("binding = 0) uniform CameraData", "binding = 5) uniform CameraData")
    fs = PV227_FS.replace("binding = 0) uniform CameraData", "binding = 5) uniform CameraData")
    text, _ = _problems(gl, "pv227", vs, fs)
    assert "'CameraData' uses binding 5" in text and "binds it to 0" in text


def test_uniform_type_mismatch(gl):
    vs = UNIFORMS_VS.replace("uniform mat3 u_normal_matrix;", "uniform mat4 u_normal_matrix;") \
        .replace("u_normal_matrix * normal", "mat3(u_normal_matrix) * normal")
    text, _ = _problems(gl, "uniforms", vs, UNIFORMS_FS)
    assert "uniform 'u_normal_matrix' is mat4" in text and "'normal_matrix_eye', which is mat3" in text
    fs = UNIFORMS_FS.replace("uniform int u_light_count;", "uniform float u_light_count;") \
        .replace("i < u_light_count", "float(i) < u_light_count")
    text, _ = _problems(gl, "uniforms", UNIFORMS_VS, fs)
    assert "'u_light_count' is float" in text and "which is int" in text


def test_unknown_uniform(gl):
    vs = UNIFORMS_VS.replace("uniform mat4 u_projection;", "uniform mat4 u_projection;\nuniform mat4 u_mvp;") \
        .replace("gl_Position = u_projection * p;", "gl_Position = u_mvp * vec4(position, 1.0);")
    text, _ = _problems(gl, "uniforms", vs, UNIFORMS_FS)
    assert "uniform 'u_mvp' (mat4) is not in profile 'uniforms'" in text
    assert "u_model_view (mat4)" in text and "u_lights[i].position (vec4|vec3)" in text  # what it offers
    text, _ = _problems(gl, "uniforms", UNIFORMS_VS.replace("u_model_view", "u_modelview"), UNIFORMS_FS)
    assert "'u_modelview'" in text and "did you mean 'u_model_view'" in text


def test_unknown_uniform_in_a_block_profile(gl):
    vs = PV227_VS.replace("out vec3 P_ws;", "uniform float u_time;\nout vec3 P_ws;") \
        .replace("P_ws = p.xyz;", "P_ws = p.xyz + u_time;")
    text, _ = _problems(gl, "pv227", vs, PV227_FS)
    assert "uniform 'u_time' (float) is not in profile 'pv227'" in text and "block CameraData (binding 0)" in text


# --------------------------------------------------------------------------- profile files

BASE_PROFILE = """
name = "t"
attributes = { position = { name = "p" }, normal = { name = "n" } }
output = { name = "c" }
"""


def _load(tmp_path, text):
    path = tmp_path / "course.toml"
    path.write_text(BASE_PROFILE + text)
    return load_profile(path), path


def test_every_builtin_profile_loads():
    names = builtin_profile_paths()
    assert {"pv227", "uniforms", "examples/cookbook", "examples/learnopengl"} <= set(names)
    for name in names:
        profile = load_profile(name)
        assert profile.description and profile.glsl_version
    assert load_profile("pv227").attribute_names == ("position", "normal")
    assert load_profile("pv227").output_name == "final_color"
    assert load_profile("uniforms").output_name == "frag_color"
    assert load_profile(PROFILES_DIR / "uniforms.toml").name == "uniforms"
    with pytest.raises(ProfileError, match="unknown profile 'pv228'"):
        load_profile("pv228")


def test_custom_profile_file_from_a_path(tmp_path):
    profile, _ = _load(tmp_path, """
[uniforms]
mvp = "model_view_projection"
"lamps[{i}].pos" = "light[{i}].position_world"
"sun.dir" = "light[0].direction_eye"
""")
    assert profile.attribute_names == ("p", "n")
    q, i = profile.resolve_uniform("lamps[5].pos")
    assert (q.name, i) == ("light[i].position_world", 5)
    assert profile.resolve_uniform("sun.dir")[0].name == "light[i].direction_eye"
    assert profile.resolve_uniform("lamps[x].pos") is None


@pytest.mark.parametrize("text, field, words", [
    ('[uniforms]\nfoo = "modle"', "uniforms.foo", "unknown quantity 'modle': did you mean 'model'"),
    ('[uniforms]\n"L[{i}].c" = "light[{i}].colour"', "uniforms.L[{i}].c", "unknown quantity 'light[{i}].colour'"),
    ('atributes = 1', "atributes", "unknown key 'atributes' (did you mean 'attributes'?)"),
    ('[uniforms]\n"L[{i}].p" = "light[0].position_eye"', "uniforms.L[{i}].p", "needs the light index '{i}'"),
    ('[uniforms]\n"L.p" = "light[{i}].position_eye"', "uniforms.L.p", "uses '{i}'"),
    ('[uniforms]\n"L.p" = "light[9].position_eye"', "uniforms.L.p", "out of range 0..7"),
    ('[uniforms]\n"a b" = "model"', "uniforms.a b", "not a GLSL uniform name"),
    ('[uniforms]\nm = 3', "uniforms.m", "must be a string"),
    ('[[blocks]]\nname = "B"\nbinding = 0\nmembers = [{ type = "vec3", name = "m", quantity = "model" }]',
     "blocks[0] (B).members[0] (m).quantity", "type vec3 does not fit quantity 'model', which is mat4"),
    ('[[blocks]]\nname = "B"\nbinding = 0\nmembers = [{ type = "mat4", name = "m", quantiy = "model" }]',
     "blocks[0] (B).members[0] (m).quantiy", "unknown key 'quantiy' (did you mean 'quantity'?)"),
    ('[[blocks]]\nname = "B"\nbinding = 0\nmembers = [{ type = "Light", name = "l", quantity = "light[0]" }]',
     "blocks[0] (B)", "unknown type 'Light'"),
    ('[[blocks]]\nname = "B"\nbinding = 0\nlayout = "std430"\nmembers = [{ type = "mat4", name = "m" }]',
     "blocks[0] (B).layout", 'layout must be "std140"'),
    ('[[blocks]]\nname = "B"\nbinding = true\nmembers = [{ type = "mat4", name = "m" }]', "blocks[0] (B).binding",
     "must be an integer, not bool (True)"),
    ('glsl_version = "430"', "glsl_version", "must be an integer, not str ('430')"),
    ('[uniforms]\na = 1\nb = "model"\nc = 2', "uniforms.a", "must be a string or an array of them or a table, not int (1); also uniforms.c: must be"),
    ('[[blocks]]\nname = "B"\nmembers = [{ type = "mat4", name = "m" }]', "blocks[0] (B).binding",
     "missing required key 'binding'"),
    ('[structs]\nS = [{ type = "vec3", name = "a", quantity = "ambient" }]\n[[blocks]]\nname = "B"\nbinding = 0\n'
     'members = [{ type = "S[4]", name = "s", quantity = "light[0]" }]',
     "structs.S[0] (a).quantity", "needs the light index '{i}'"),
    ('[structs]\nS = [{ type = "vec3", name = "a", quantity = "ambient" }]\n[[blocks]]\nname = "B"\nbinding = 0\n'
     'members = [{ type = "S", name = "s", quantity = "camera" }]',
     "blocks[0] (B).members[0] (s).quantity", "'camera' is not a struct prefix"),
])
def test_profile_file_errors_name_file_and_field(tmp_path, text, field, words):
    with pytest.raises(ProfileError) as info:
        _load(tmp_path, text)
    err = info.value
    assert err.file == str(tmp_path / "course.toml") and err.field == field, (err.field, str(err))
    assert words in str(err)


def test_profile_file_structural_errors(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\n[attributes\n')
    with pytest.raises(ProfileError, match="invalid TOML") as info:
        load_profile_file(path)
    assert info.value.line == 2
    with pytest.raises(ProfileError, match="missing required key 'output'"):
        parse_profile({"attributes": {"position": {"name": "a"}, "normal": {"name": "b"}}}, source="x.toml")
    with pytest.raises(ProfileError, match="no such profile file"):
        load_profile(tmp_path / "nope.toml")
    with pytest.raises(ProfileError) as info:
        parse_profile({"attributes": {"position": {"name": "a", "type": "vec2"}, "normal": {"name": "b"}},
                       "output": {"name": "c"}}, source="x.toml")
    assert info.value.field == "attributes.position.type" and "vec3 or vec4" in str(info.value)


# --------------------------------------------------------------------------- documentation

def test_docs_name_every_quantity_and_every_uniforms_profile_name():
    docs = (ROOT / "docs" / "profiles.md").read_text()
    for name in VOCABULARY:
        shown = name.replace("light[i].", "")
        assert f"`{shown}`" in docs or f"`{name}`" in docs, name
    for spec in load_profile("uniforms").uniforms:
        assert f"`{spec.display}`" in docs, spec.display
    for block in load_profile("pv227").blocks:
        assert block.name in docs


def test_the_example_profile_in_the_docs_is_valid(tmp_path):
    docs = (ROOT / "docs" / "profiles.md").read_text()
    (example,) = [b for b in re.findall(r"```toml\n(.*?)```", docs, re.S) if b.startswith('name = "course"')]
    path = tmp_path / "course.toml"
    path.write_text(example)
    profile = load_profile(path)
    (block,) = profile.blocks
    assert block.size == 16 + 8 * 32
    assert profile.resolve_uniform("lightPos[3]")[1] == 3
    paths = {bl.leaf.path: bl for bl in block.leaves}
    assert paths["lamps[7].pad"].quantities == (None,) and paths["lamps[7].colour"].quantities[0][0].index == 7


def test_plain_uniforms_read_back_through_gl(gl):
    """What the `uniforms` profile writes is the eye-space data (column-major matrices, int count)."""
    scene, obj = EIGHT_LIGHTS, EIGHT_LIGHTS.objects[0]
    geometry = object_geometry(obj)
    program = _program(gl, UNIFORMS_VS, UNIFORMS_FS)
    try:
        with load_profile("uniforms").binder(gl, program) as binder:
            binder.bind_scene(scene, (64, 48))
            binder.bind_object(obj, geometry)
            value = lambda name: np.asarray(program[name].value, np.float64)  # noqa: E731
            view = scene.camera.view_matrix()
            mv = view @ geometry.model
            np.testing.assert_allclose(value("u_model_view"), mv.T.ravel(), rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(value("u_projection"), scene.camera.projection_matrix(64 / 48).T.ravel(),
                                       rtol=1e-6)
            np.testing.assert_allclose(value("u_normal_matrix"), np.linalg.inv(mv[:3, :3]).T.T.ravel(), rtol=1e-5)
            assert program["u_light_count"].value == 8
            for i, light in enumerate(scene.lights):
                np.testing.assert_allclose(value(f"u_lights[{i}].position"), view @ light.position_w,
                                           rtol=1e-6, atol=1e-6)
                np.testing.assert_allclose(value(f"u_lights[{i}].attenuation"), light.attenuation, rtol=1e-6)
            spot = scene.lights[2]
            np.testing.assert_allclose(value("u_lights[2].spot_direction"), view[:3, :3] @ spot.spot_direction,
                                       rtol=1e-6, atol=1e-6)
            assert program["u_lights[2].spot_cos_cutoff"].value == pytest.approx(spot.spot_cos_cutoff)
            assert program["u_material.shininess"].value == 42.0
    finally:
        program.release()


def test_arrays_of_plain_uniforms_and_vec3_positions(gl, tmp_path):
    path = tmp_path / "arrays.toml"
    path.write_text(BASE_PROFILE + '[uniforms]\nmvp = "model_view_projection"\n'
                    '"lightPos[{i}]" = "light[{i}].position_world"\n"lightCol[{i}]" = "light[{i}].diffuse"\n')
    vs = "#version 330 core\nin vec3 p;\nin vec3 n;\nuniform mat4 mvp;\nout vec3 nn;\n" \
         "void main() { nn = n; gl_Position = mvp * vec4(p, 1.0); }\n"
    fs = "#version 330 core\nuniform vec3 lightPos[10];\nuniform vec3 lightCol[10];\nin vec3 nn;\nout vec4 c;\n" \
         "void main() { vec3 s = vec3(0.0); for (int i = 0; i < 10; ++i) s += lightPos[i] * lightCol[i];\n" \
         "c = vec4(s + nn, 1.0); }\n"
    program = _program(gl, vs, fs)
    scene, obj = EIGHT_LIGHTS, EIGHT_LIGHTS.objects[0]
    try:
        with load_profile(path).binder(gl, program) as binder:
            binder.bind_scene(scene, (64, 48))
            binder.bind_object(obj, object_geometry(obj))
            got = np.asarray(program["lightPos"].value, np.float64)
            assert got.shape == (10, 3)
            for i, light in enumerate(scene.lights):
                np.testing.assert_allclose(got[i], light.position_w[:3], rtol=1e-6)
            assert np.all(np.asarray(program["lightCol"].value)[8:] == 0)  # past the scene's lights: dark
    finally:
        program.release()


def test_profiles_pickle_for_sandbox_workers():
    import pickle

    for name in ("pv227", "uniforms", "examples/cookbook", "examples/learnopengl"):
        profile = load_profile(name)
        again = pickle.loads(pickle.dumps(profile))
        assert again == profile and again.path == profile.path
        assert again.resolve_uniform("u_lights[3].position") == profile.resolve_uniform("u_lights[3].position")
        assert pickle.loads(pickle.dumps(profile)) is again  # parsed once per process: every job carries one
    # another file's data (the same name) is parsed anew, never taken for the one before
    pv227 = load_profile("pv227")
    changed = dataclasses.replace(pv227, raw={**pv227.raw, "description": "another course's pv227"})
    again = pickle.loads(pickle.dumps(changed))
    assert again.description == "another course's pv227" and again is not pickle.loads(pickle.dumps(pv227))


def test_every_direction_handed_over_is_a_unit_vector():
    """Spot directions and directional lights' directions reach a program as unit vectors in world and eye space,
    through every quantity a profile (built-in or a course's own) can map, whatever length the scene wrote
    (EIGHT_LIGHTS writes lengths from 1.02 to 7.6)."""
    from grader.engine.render import scene_matrices
    from grader.interface.profiles import FrameContext

    scene = EIGHT_LIGHTS
    m = scene_matrices(scene, (64, 48))
    frame = FrameContext(scene, m["view"], m["projection"], 8)
    written = [np.linalg.norm(v) for v in ([1.0 + k, 2.0, -0.5 * k] if k % 3 == 0 else [0.1 * k, -1.0, 0.2]
                                           for k in range(8) if k % 3 != 1)]
    assert max(abs(n - 1.0) for n in written) > 0.01  # the file's vectors are not unit
    checked = 0
    for i, light in enumerate(scene.lights):
        names = {"spot": ["spot_direction_world", "spot_direction_eye"],
                 "directional": ["direction_world", "direction_eye", "position_world", "position_eye"]}
        for name in names.get(light.type, []):
            value = np.asarray(VOCABULARY[f"light[i].{name}"].compute(frame, None, i), np.float64)[:3]
            assert abs(np.linalg.norm(value) - 1.0) < 1e-12, (i, name, value)
            checked += 1
    assert checked == 3 * 4 + 2 * 2
