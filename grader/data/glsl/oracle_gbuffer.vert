#version 430 core
// Oracle G-buffer pass, vertex stage. World-space position and normal are computed per vertex in numpy
// float64 (grader/oracle.py) and arrive as attributes; this stage only projects and passes them on.

in vec3 world_position;
in vec3 world_normal;
#ifdef ORACLE_TEXCOORD
in vec2 world_texcoord;  // texture coordinates, for lighting maps sampled in numpy
out vec2 v_texcoord;
#endif

uniform mat4 u_view_projection;  // world -> clip

out vec3 v_position;
out vec3 v_normal;

void main() {
    v_position = world_position;
    v_normal = world_normal;
#ifdef ORACLE_TEXCOORD
    v_texcoord = world_texcoord;
#endif
    gl_Position = u_view_projection * vec4(world_position, 1.0);
}
