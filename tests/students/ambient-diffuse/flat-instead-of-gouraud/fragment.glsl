#version 330 core

flat in vec3 gouraud_color;
out vec4 frag_color;

void main()
{
    frag_color = vec4(gouraud_color, 1.0);
}
