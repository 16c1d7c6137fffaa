#version 430 core

// Phong shading: pass world-space position and normal, light in the fragment shader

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

out VertexData {
    vec3 position_ws;
    vec3 normal_ws;
} out_data;

void main()
{
    vec4 p = model.model * position;
    out_data.position_ws = p.xyz / p.w;
    out_data.normal_ws = normalize(model.model_it * normal);
    gl_Position = camera.projection * camera.view * p;
}
