#version 430 core
// Oracle G-buffer pass, vertex stage. World-space position and normal are computed per vertex in numpy
// float64 (grader/oracle.py) and arrive as attributes; this stage only projects and passes them on.

in vec3 world_position;
in vec3 world_normal;

uniform mat4 u_view_projection;  // world -> clip

out vec3 v_position;
out vec3 v_normal;

void main() {
    v_position = world_position;
    v_normal = world_normal;
    gl_Position = u_view_projection * vec4(world_position, 1.0);
}
