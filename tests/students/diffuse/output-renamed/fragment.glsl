#version 430 core

// The colour output named as in another tutorial: the framework binds the only output by location 0.
in vec3 vertex_color;

layout(location = 0) out vec4 out_color;

void main()
{
    out_color = vec4(vertex_color, 1.0);
}
