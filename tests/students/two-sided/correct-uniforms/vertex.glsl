#version 330 core

layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;

uniform mat4 u_model_view;
uniform mat4 u_projection;
uniform mat3 u_normal_matrix;

out vec3 v_pos;      // eye space
out vec3 v_normal;   // eye space

void main()
{
    vec4 pos = u_model_view * vec4(position, 1.0);
    v_pos = pos.xyz;
    v_normal = normalize(u_normal_matrix * normal);
    gl_Position = u_projection * pos;
}
