#version 330 core

layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;

uniform mat4 u_model_view;
uniform mat4 u_projection;

void main()
{
    gl_Position = u_projection * u_model_view * vec4(position, 1.0);
}
