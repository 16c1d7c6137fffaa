#version 430 core

// Lambert diffuse, Gouraud: the colour is computed here and interpolated.

layout(location = 0) in vec4 position;
layout(location = 1) in vec3 normal;

layout(std140, binding = 0) uniform CameraData {
    mat4 projection;
    mat4 projection_inv;
    mat4 view;
    mat4 view_inv;
    mat3 view_it;
    vec3 eye_position;
} u_camera;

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
} u_model;

layout(std140, binding = 3) uniform MaterialData {
    vec3 ambient;
    vec3 diffuse;
    float alpha;
    vec3 specular;
    float shininess;
} u_material;

out vec3 vertex_color;

void main()
{
    vec4 world_pos = u_model.model * position;
    vec3 N = normalize(u_model.model_it * normal);

    // directional light: position.xyz is the direction towards the light
    vec3 L = normalize(lights[0].position.xyz);
    float NdotL = max(dot(N, L), 0.0);

    vertex_color = NdotL * lights[0].diffuse * u_material.diffuse;

    gl_Position = u_camera.projection * u_camera.view * world_pos;
}
