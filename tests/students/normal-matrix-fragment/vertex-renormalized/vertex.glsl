#version 430 core

// Written for the lecture: normalised after the normal matrix and again per fragment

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
} object;

out vec3 world_position;
out vec3 world_normal;

void main()
{
    mat3 normal_matrix = transpose(inverse(mat3(object.model)));
    world_normal = normalize(normal_matrix * normal);
    world_position = (object.model * position).xyz;
    gl_Position = camera.projection * camera.view * vec4(world_position, 1.0);
}
