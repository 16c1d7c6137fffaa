#version 430 core
// Oracle pass for per-vertex lighting, fragment stage: writes the interpolated (or flat) data unchanged.

#ifdef ORACLE_FLAT
flat in vec4 v_data;
#else
in vec4 v_data;
#endif

layout(location = 0) out vec4 out_data;

void main() {
    out_data = v_data;
}
