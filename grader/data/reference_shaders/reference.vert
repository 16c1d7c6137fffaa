#version 430 core
// Reference vertex stage. SHADING_FLAT / SHADING_GOURAUD light here; SHADING_PHONG passes P and N on.
// Mistake hooks (see lighting.glsl): MISTAKE_MODEL_MATRIX_NORMALS, MISTAKE_NO_VERTEX_RENORMALIZE, MISTAKE_ONE_SIDED,
// MISTAKE_VERTEX_RENORMALIZED.
// Conventions: RENORMALIZE_FRAGMENT_ONLY, TWO_SIDED (see lighting.glsl).
#include "lighting.glsl"

layout(location = 0) in vec4 position;  // object space
layout(location = 1) in vec3 normal;    // object space
#ifdef HAS_TEXTURES
layout(location = 2) in vec2 texcoord;  // the lighting maps' coordinates
#endif

uniform mat4 u_model;            // object -> world
uniform mat3 u_model_it;         // inverse transpose of the upper 3x3 of u_model (the normal matrix)
uniform mat4 u_view_projection;  // world -> clip

#if defined(SHADING_FLAT)
flat out vec3 v_colour;
#elif defined(SHADING_GOURAUD)
out vec3 v_colour;
#else
out vec3 v_position_world;
out vec3 v_normal_world;
#endif
#if defined(HAS_TEXTURES) && defined(SHADING_PHONG)
out vec2 v_texcoord;
#endif

#if defined(TWO_SIDED) && !defined(MISTAKE_ONE_SIDED) && defined(SHADING_FLAT)
flat out vec3 v_colour_back;     // two-sided per-vertex lighting: the back face's colour, lit with -N
#elif defined(TWO_SIDED) && !defined(MISTAKE_ONE_SIDED) && defined(SHADING_GOURAUD)
out vec3 v_colour_back;
#endif

void main() {
    vec4 P = u_model * position;
#if defined(RENORMALIZE_FRAGMENT_ONLY) && defined(SHADING_PHONG)
    // renormalize = "fragment": the normal matrix's output is interpolated as it is, normalised when lit
#if defined(MISTAKE_MODEL_MATRIX_NORMALS)
    vec3 N = mat3(u_model) * normal;
#elif defined(MISTAKE_VERTEX_RENORMALIZED)
    vec3 N = safe_normalize(u_model_it * normal);
#else
    vec3 N = u_model_it * normal;
#endif
#elif defined(MISTAKE_MODEL_MATRIX_NORMALS)
    vec3 N = safe_normalize(mat3(u_model) * normal);
#elif defined(MISTAKE_NO_VERTEX_RENORMALIZE)
    vec3 N = u_model_it * normal;
#else
    vec3 N = safe_normalize(u_model_it * normal);  // renormalised after the normal matrix
#endif
    gl_Position = u_view_projection * P;
#if defined(SHADING_FLAT) || defined(SHADING_GOURAUD)
#ifdef HAS_TEXTURES
    sample_maps(texcoord);  // per-vertex lighting: the maps at the vertex, like its other material data
#endif
    v_colour = shade(P.xyz / P.w, N);
#if defined(TWO_SIDED) && !defined(MISTAKE_ONE_SIDED)
    v_colour_back = shade(P.xyz / P.w, -N);
#endif
#else
#ifdef HAS_TEXTURES
    v_texcoord = texcoord;
#endif
    v_position_world = P.xyz / P.w;
    v_normal_world = N;
#endif
}
