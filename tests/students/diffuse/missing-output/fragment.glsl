#version 430 core

in vec3 vertex_color;

layout(location = 1) out vec4 out_color;  // the framework reads location 0

void main()
{
    out_color = vec4(vertex_color, 1.0);
}
