#version 430 core
// Oracle G-buffer pass, fragment stage: interpolated world position (+ object index) and world normal,
// written unchanged to float32 attachments, and whether the face is a front face. No lighting happens on the GPU.

in vec3 v_position;
in vec3 v_normal;

uniform float u_object;  // index of the object in the scene, read back to pick its material

layout(location = 0) out vec4 out_position;
layout(location = 1) out vec4 out_normal;
#ifdef ORACLE_TEXCOORD
in vec2 v_texcoord;
layout(location = 2) out vec4 out_texcoord;
#endif

void main() {
    out_position = vec4(v_position, u_object);
    out_normal = vec4(v_normal, gl_FrontFacing ? 1.0 : 0.0);  // w: front face (two-sided lighting)
#ifdef ORACLE_TEXCOORD
    out_texcoord = vec4(v_texcoord, 0.0, 0.0);
#endif
}
