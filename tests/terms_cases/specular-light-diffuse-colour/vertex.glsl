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

layout(std140, binding = 2) uniform ModelData {
    mat4 model;
    mat4 model_inv;
    mat3 model_it;
} model;

out vec3 vs_position_ws;
out vec3 vs_normal_ws;

void main()
{
    vs_position_ws = vec3(model.model * position);
    vs_normal_ws = normalize(model.model_it * normal);
    gl_Position = camera.projection * camera.view * model.model * position;
}
