#version 330 core

layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;

uniform mat4 u_model_view;
uniform mat4 u_projection;
uniform mat3 u_normal_matrix;

out vec3 eye_position;
out vec3 eye_normal;

void main()
{
    vec4 p = u_model_view * vec4(position, 1.0);
    eye_position = p.xyz;
    eye_normal = u_normal_matrix * normal;
    gl_Position = u_projection * p;
}
