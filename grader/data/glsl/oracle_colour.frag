#version 430 core
// Oracle pass for per-vertex lighting, fragment stage: writes the interpolated (or flat) data unchanged.

#ifdef ORACLE_FLAT
flat in vec4 v_data;
#ifdef ORACLE_TWO_SIDED
flat in vec4 v_back;
#endif
#else
in vec4 v_data;
#ifdef ORACLE_TWO_SIDED
in vec4 v_back;
#endif
#endif

layout(location = 0) out vec4 out_data;

void main() {
#ifdef ORACLE_TWO_SIDED
    out_data = gl_FrontFacing ? v_data : v_back;  // two-sided lighting: the back face's colour
#else
    out_data = v_data;
#endif
}
