#version 430 core
// Oracle pass for per-vertex lighting (flat, Gouraud): the colours are computed per vertex in numpy
// float64 (grader/oracle.py); GL only interpolates them (or, with ORACLE_FLAT, picks the provoking
// vertex's). `vertex_data.a` carries how much the vertex's colour could change if a float comparison
// near its threshold went the other way (see oracle.render).

in vec3 world_position;
in vec4 vertex_data;  // rgb: colour, a: undecided amount
#ifdef ORACLE_TWO_SIDED
in vec4 vertex_back;  // the same for the back face (two-sided lighting)
#endif

uniform mat4 u_view_projection;  // world -> clip

#ifdef ORACLE_FLAT
flat out vec4 v_data;
#ifdef ORACLE_TWO_SIDED
flat out vec4 v_back;
#endif
#else
out vec4 v_data;
#ifdef ORACLE_TWO_SIDED
out vec4 v_back;
#endif
#endif

void main() {
    v_data = vertex_data;
#ifdef ORACLE_TWO_SIDED
    v_back = vertex_back;
#endif
    gl_Position = u_view_projection * vec4(world_position, 1.0);
}
