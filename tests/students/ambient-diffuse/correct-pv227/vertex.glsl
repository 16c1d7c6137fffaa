#version 430 core

layout(location = 0) in vec4 position;
layout(location = 1) in vec3 normal;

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
} model;

layout(std140, binding = 3) uniform MaterialData {
    vec3 ambient;
    vec3 diffuse;
    float alpha;
    vec3 specular;
    float shininess;
} material;

out vec3 vs_color;

void main()
{
    vec3 N = normalize(model.model_it * normal);

    vec3 color = material.ambient * global_ambient_color;
    for (int i = 0; i < lights_count; i++) {
        vec3 L = lights[i].position.xyz;
        color += material.ambient * lights[i].ambient;
        color += material.diffuse * lights[i].diffuse * max(dot(N, L), 0.0);
    }
    vs_color = color;

    gl_Position = camera.projection * camera.view * model.model * position;
}
