#version 430 core
// Reference fragment stage. Mistake hook (see lighting.glsl): MISTAKE_NO_FRAGMENT_RENORMALIZE.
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

layout(location = 0) out vec4 final_color;

void main() {
#if defined(SHADING_FLAT) || defined(SHADING_GOURAUD)
    final_color = vec4(clamp(v_colour, 0.0, 1.0), 1.0);  // interpolation may overshoot 1 by rounding
#else
#ifdef HAS_TEXTURES
    sample_maps(v_texcoord);
#endif
#ifdef MISTAKE_NO_FRAGMENT_RENORMALIZE
    final_color = vec4(shade(v_position_world, v_normal_world), 1.0);
#else
    // renormalised again: interpolation shortens normals
    final_color = vec4(shade(v_position_world, safe_normalize(v_normal_world)), 1.0);
#endif
#endif
}
