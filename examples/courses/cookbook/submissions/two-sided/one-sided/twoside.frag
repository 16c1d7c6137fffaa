#version 430
in vec3 FrontColor;
in vec3 BackColor;

layout (location = 0) out vec4 FragColor;

void main() {
    FragColor = vec4(FrontColor, 1.0);  // the mistake: the back faces get the front colour
}
