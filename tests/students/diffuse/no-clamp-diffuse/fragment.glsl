#version 430 core

in vec3 vertex_color;

layout(location = 0) out vec4 final_color;

void main()
{
    final_color = vec4(vertex_color, 1.0);
}
