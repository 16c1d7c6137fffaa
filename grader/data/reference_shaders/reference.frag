#version 430 core
// Reference fragment stage. Mistake hooks (see lighting.glsl): MISTAKE_NO_FRAGMENT_RENORMALIZE, MISTAKE_ONE_SIDED.
// Convention: TWO_SIDED (see lighting.glsl).
#include "lighting.glsl"

#if defined(SHADING_FLAT)
flat in vec3 v_colour;
#elif defined(SHADING_GOURAUD)
in vec3 v_colour;
#else
in vec3 v_position_world;
in vec3 v_normal_world;
#endif
#if defined(HAS_TEXTURES) && defined(SHADING_PHONG)
in vec2 v_texcoord;
#endif

#if defined(TWO_SIDED) && !defined(MISTAKE_ONE_SIDED) && defined(SHADING_FLAT)
flat in vec3 v_colour_back;
#elif defined(TWO_SIDED) && !defined(MISTAKE_ONE_SIDED) && defined(SHADING_GOURAUD)
in vec3 v_colour_back;
#endif

layout(location = 0) out vec4 final_color;

void main() {
#if defined(SHADING_FLAT) || defined(SHADING_GOURAUD)
#if defined(TWO_SIDED) && !defined(MISTAKE_ONE_SIDED)
    vec3 colour = gl_FrontFacing ? v_colour : v_colour_back;  // two-sided: the back face's own colour
#else
    vec3 colour = v_colour;
#endif
#ifdef TERMS_ONLY
    final_color = vec4(colour, 1.0);  // one term, unclamped (lighting.glsl, TERMS_ONLY)
#else
    final_color = vec4(clamp(colour, 0.0, 1.0), 1.0);  // interpolation may overshoot 1 by rounding
#endif
#else
#ifdef HAS_TEXTURES
    sample_maps(v_texcoord);
#endif
#ifdef MISTAKE_NO_FRAGMENT_RENORMALIZE
    vec3 N = v_normal_world;
#else
    // renormalised again: interpolation shortens normals
    vec3 N = safe_normalize(v_normal_world);
#endif
#if defined(TWO_SIDED) && !defined(MISTAKE_ONE_SIDED)
    if (!gl_FrontFacing) N = -N;  // two-sided: a back face is lit with the flipped normal
#endif
    final_color = vec4(shade(v_position_world, N), 1.0);
#endif
}
