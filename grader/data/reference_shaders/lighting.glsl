// Reference lighting of the PV227 lecture, world space, lab-framework conventions.
// Switched by #defines derived from the scene's effects (see grader/shaders.py):
//   HAS_AMBIENT HAS_DIFFUSE HAS_SPECULAR SPECULAR_BLINN_PHONG|SPECULAR_PHONG
//   HAS_POSITIONAL HAS_SPOT HAS_ATTENUATION LIGHT_COUNT=n
//   CLAMP_AFTER_INTERPOLATION (Gouraud only): the equally valid variant that clamps after interpolating
//   HAS_TEXTURES: lighting maps (the scene's textures) multiply the material's colours, see "Textures" below
// Lighting conventions of the assignment (grader/spec/conventions.py; none defined = the lecture's):
//   SPECULAR_UNGATED           specular_gating = "none": the specular term also where N.L <= 0
//   SPOT_SMOOTH                spot_edge = "smooth": fades from the inner cone (spot_cos_inner) to the outer
//   RENORMALIZE_FRAGMENT_ONLY  renormalize = "fragment" (reference.vert, per-fragment shading only)
//   TWO_SIDED                  two_sided = true: back faces lit with -N (reference.vert / reference.frag)
// Nothing here relies on what GLSL leaves undefined: pow(0, 0), pow(x < 0, y), normalize(0),
// normalize of an overflowing vector, inversesqrt(0).
//
// Known student mistakes (grader/mistakes.py): each MISTAKE_ define turns the reference into the image a
// student's shader with that one mistake renders. At most one is defined at a time; with none defined the
// program is exactly the reference. Where it is hooked in:
//   reference.frag  MISTAKE_NO_FRAGMENT_RENORMALIZE    interpolated normal used as is
//   reference.vert  MISTAKE_NO_VERTEX_RENORMALIZE      normal not normalised after the normal matrix
//   reference.vert  MISTAKE_MODEL_MATRIX_NORMALS       normal transformed by mat3(model), not the normal matrix
//   lighting.glsl   MISTAKE_NO_GLOBAL_AMBIENT          global ambient left out
//   lighting.glsl   MISTAKE_EYE_REVERSED               V = normalize(P - eye)
//   lighting.glsl   MISTAKE_EYE_AT_ORIGIN              V = normalize(-P): the eye-space formula in world space
//   lighting.glsl   MISTAKE_FIRST_LIGHT_ONLY           the light loop stops after light 0
//   lighting.glsl   MISTAKE_LIGHT_EYE_SPACE            light position times u_view (eye space), P and N in world
//   lighting.glsl   MISTAKE_DIRECTIONAL_AS_POINT       L = normalize(light.xyz - P) also for w = 0
//   lighting.glsl   MISTAKE_LIGHT_REVERSED             L = normalize(P - light)
//   lighting.glsl   MISTAKE_NO_ATTENUATION             attenuation left out
//   lighting.glsl   MISTAKE_ATTENUATION_LINEAR         k0 + k1 d + k2 d instead of k2 d^2
//   lighting.glsl   MISTAKE_SPOT_AMBIENT               the spot cone also scales the light's ambient
//   lighting.glsl   MISTAKE_SPOT_ANGLE                 acos(c) (an angle) compared with the cosine cutoff
//   lighting.glsl   MISTAKE_SPOT_INVERTED              lit where c < cos(cutoff)
//   lighting.glsl   MISTAKE_NO_CLAMP_NDOTL             diffuse uses N.L without max(0, .)
//   lighting.glsl   MISTAKE_SPECULAR_NOT_GATED         specular also where N.L <= 0
//   lighting.glsl   MISTAKE_REFLECT_SIGN               R = reflect(L, N) instead of reflect(-L, N)
//   lighting.glsl   MISTAKE_HALF_NOT_NORMALIZED        H = L + V
//   lighting.glsl   MISTAKE_NO_CLAMP_SPECULAR          pow(cos_beta, s) without max(0, .)
//   lighting.glsl   MISTAKE_SHININESS_IGNORED          specular exponent 1
//   lighting.glsl   MISTAKE_SPECULAR_DIFFUSE_COLOUR    highlight coloured by the diffuse material
//   lighting.glsl   MISTAKE_SPECULAR_GATED             (SPECULAR_UNGATED) specular gated by N.L > 0 all the same
//   lighting.glsl   MISTAKE_SPOT_HARD_EDGE             (SPOT_SMOOTH) the lecture's hard cutoff at the outer cone
//   reference.*     MISTAKE_ONE_SIDED                  (TWO_SIDED) back faces lit with N as it is
//   reference.vert  MISTAKE_VERTEX_RENORMALIZED        (RENORMALIZE_FRAGMENT_ONLY) normalised before interpolation
// (Phong <-> Blinn-Phong and Gouraud/flat for a finer shading are lighting-model swaps, not defines.)
//
// Term renders (grader/grading/terms.py): with TERMS_ONLY defined the program returns one term of the sum,
// unclamped (the sum of all reference terms, clamped, is the reference), chosen by two uniforms, so that one
// program draws every term of a scene: u_term_light = i and u_term_kind =
//   0 (TERM_AMBIENT)            Ma (global ambient + sum of the lights' attenuated ambient)
//   1 (TERM_DIFFUSE)            Md * light i's diffuse term
//   2 (TERM_SPECULAR)           Ms * light i's specular term
//   3 (TERM_DIFFUSE_BACK)       Md * light i's diffuse from the other side: factor * Ld * max(-N.L, 0)
//   4 (TERM_SPECULAR_UNGATED)   Ms * light i's specular term where the reference gates it off (N.L <= 0)
//   5 (TERM_SPECULAR_BROAD)     light i's specular of exponent 1, signed: Ms * factor * Ls * cos_beta where gated
//                               (the fit clamps it at 0; negative marks where pow(cos_beta, s) is undefined)
//   6 (TERM_SPECULAR_NARROW)    light i's specular of exponent 4 x shininess

// Only the members an effect needs are declared, so a program compiles (and binds) nothing it does not use.
struct Light {
    vec4 position;        // w = 0: directional, xyz points towards the light; w = 1: point/spot position
    vec3 ambient;
#ifdef HAS_DIFFUSE
    vec3 diffuse;
#endif
#ifdef HAS_SPECULAR
    vec3 specular;
#endif
#ifdef HAS_SPOT
    vec3 spot_direction;  // where the cone points
    float spot_exponent;
    float spot_cos_cutoff; // cos(half-angle); -1 for lights that are not spots
#endif
#if defined(HAS_SPOT) && defined(SPOT_SMOOTH)
    float spot_cos_inner;  // cos(inner cone half-angle); spot_cos_cutoff when the light has no inner cone
#endif
#ifdef HAS_ATTENUATION
    vec3 attenuation;     // (constant, linear, quadratic)
#endif
};

struct Material {
    vec3 ambient;
#ifdef HAS_DIFFUSE
    vec3 diffuse;
#endif
#ifdef HAS_SPECULAR
    vec3 specular;
    float shininess;
#endif
};

uniform vec3 u_eye_position;   // world space
uniform vec3 u_global_ambient;
uniform Material u_material;
#if LIGHT_COUNT > 0
uniform Light u_lights[LIGHT_COUNT];
#endif
#ifdef MISTAKE_LIGHT_EYE_SPACE
uniform mat4 u_view;           // world -> eye, used only by this mistake
#endif

// ---- Textures (HAS_TEXTURES): lighting maps, sampled by sample_maps() before shade(); the filtering (bilinear,
// repeating, no mipmaps) is the textures' state, grader/engine/textures.py. A material without a map has white.
#ifdef HAS_TEXTURES
uniform sampler2D u_ambient_map;
uniform sampler2D u_diffuse_map;
uniform sampler2D u_specular_map;
vec3 map_ambient = vec3(1.0);
vec3 map_diffuse = vec3(1.0);
vec3 map_specular = vec3(1.0);
void sample_maps(vec2 uv) {
    map_ambient = textureLod(u_ambient_map, uv, 0.0).rgb;
    map_diffuse = textureLod(u_diffuse_map, uv, 0.0).rgb;
    map_specular = textureLod(u_specular_map, uv, 0.0).rgb;
}
#define MAP_AMBIENT map_ambient
#define MAP_DIFFUSE map_diffuse
#define MAP_SPECULAR map_specular
#else
#define MAP_AMBIENT vec3(1.0)
#define MAP_DIFFUSE vec3(1.0)
#define MAP_SPECULAR vec3(1.0)
#endif
// ---- end of Textures

// Length-safe normalise: scale by the largest component first so that squaring neither overflows
// (|v| ~ 1e20) nor underflows (|v| ~ 1e-20); the zero vector (and NaN) maps to zero.
vec3 safe_normalize(vec3 v) {
    float m = max(max(abs(v.x), abs(v.y)), abs(v.z));
    if (!(m > 0.0) || isinf(m)) return vec3(0.0);
    vec3 s = v / m;
    return s * inversesqrt(dot(s, s));
}

float safe_length(vec3 v) {
    float m = max(max(abs(v.x), abs(v.y)), abs(v.z));
    if (!(m > 0.0)) return 0.0;
    vec3 s = v / m;
    return m * sqrt(dot(s, s));
}

// x^s for x in [-1, 1]: s = 0 gives 1 (also for x = 0), x <= 0 with s > 0 gives 0.
float safe_pow(float x, float s) {
    if (s <= 0.0) return 1.0;
    return x > 0.0 ? pow(x, s) : 0.0;
}

#ifdef TERMS_ONLY
uniform int u_term_kind;   // see the header: 0 ambient, 1 diffuse, 2 specular, 3 diffuse-back, 4 specular-ungated,
                           // 5 specular-broad, 6 specular-narrow
uniform int u_term_light;  // the light of a diffuse or specular term
#endif

vec3 shade(vec3 P, vec3 N) {
#ifdef TERMS_ONLY
    vec3 term = vec3(0.0);
#endif
#ifdef MISTAKE_NO_GLOBAL_AMBIENT
    vec3 ambient = vec3(0.0);
#else
    vec3 ambient = u_global_ambient;
#endif
    vec3 diffuse = vec3(0.0);
    vec3 specular = vec3(0.0);
#if LIGHT_COUNT > 0
#if defined(MISTAKE_EYE_REVERSED)
    vec3 V = safe_normalize(P - u_eye_position);
#elif defined(MISTAKE_EYE_AT_ORIGIN)
    vec3 V = safe_normalize(-P);
#else
    vec3 V = safe_normalize(u_eye_position - P);
#endif
#ifdef MISTAKE_FIRST_LIGHT_ONLY
    for (int i = 0; i < 1; ++i) {
#else
    for (int i = 0; i < LIGHT_COUNT; ++i) {
#endif
#ifdef MISTAKE_LIGHT_EYE_SPACE
        vec4 light_position = u_view * u_lights[i].position;
#else
        vec4 light_position = u_lights[i].position;
#endif
#if defined(MISTAKE_DIRECTIONAL_AS_POINT)
        vec3 to_light = light_position.xyz - P;
#elif defined(HAS_POSITIONAL)
        vec3 to_light = light_position.xyz - P * light_position.w;
#else
        vec3 to_light = light_position.xyz;
#endif
        vec3 L = safe_normalize(to_light);
#ifdef MISTAKE_LIGHT_REVERSED
        L = -L;
#endif
        float factor = 1.0;  // attenuation: ambient, diffuse, specular
#ifdef HAS_ATTENUATION
        if (light_position.w != 0.0) {
            float d = safe_length(to_light);
            vec3 k = u_lights[i].attenuation;
#if defined(MISTAKE_NO_ATTENUATION)
            float denom = 1.0;
#elif defined(MISTAKE_ATTENUATION_LINEAR)
            float denom = k.x + k.y * d + k.z * d;
#else
            float denom = k.x + k.y * d + k.z * d * d;
#endif
            factor = 1.0 / max(denom, 1e-30);
        }
#endif
#if defined(HAS_AMBIENT) && !defined(MISTAKE_SPOT_AMBIENT)
        ambient += factor * u_lights[i].ambient;
#endif
#ifdef HAS_SPOT
        if (u_lights[i].spot_cos_cutoff > -1.0) {  // spot: scales diffuse and specular, not ambient
            float c = dot(-L, safe_normalize(u_lights[i].spot_direction));
#if defined(SPOT_SMOOTH) && !defined(MISTAKE_SPOT_HARD_EDGE)
            // smooth edge: clamp((c - cos outer) / (cos inner - cos outer), 0, 1); no inner cone: hard at the cutoff
            float width = u_lights[i].spot_cos_inner - u_lights[i].spot_cos_cutoff;
            float edge = width > 0.0 ? clamp((c - u_lights[i].spot_cos_cutoff) / width, 0.0, 1.0)
                                     : (c > u_lights[i].spot_cos_cutoff ? 1.0 : 0.0);
            factor *= edge * safe_pow(c, u_lights[i].spot_exponent);
#elif defined(MISTAKE_SPOT_ANGLE)
            factor *= acos(clamp(c, -1.0, 1.0)) < u_lights[i].spot_cos_cutoff ? safe_pow(c, u_lights[i].spot_exponent) : 0.0;
#elif defined(MISTAKE_SPOT_INVERTED)
            factor *= c < u_lights[i].spot_cos_cutoff ? safe_pow(c, u_lights[i].spot_exponent) : 0.0;
#else
            factor *= c > u_lights[i].spot_cos_cutoff ? safe_pow(c, u_lights[i].spot_exponent) : 0.0;
#endif
        }
#endif
#if defined(HAS_AMBIENT) && defined(MISTAKE_SPOT_AMBIENT)
        ambient += factor * u_lights[i].ambient;
#endif
        float NdotL = dot(N, L);
#ifdef HAS_DIFFUSE
#ifdef MISTAKE_NO_CLAMP_NDOTL
        diffuse += factor * u_lights[i].diffuse * NdotL;
#else
        diffuse += factor * u_lights[i].diffuse * max(NdotL, 0.0);
#endif
#ifdef TERMS_ONLY
        if (i == u_term_light && u_term_kind == 1)
            term += u_material.diffuse * MAP_DIFFUSE * factor * u_lights[i].diffuse * max(NdotL, 0.0);
        if (i == u_term_light && u_term_kind == 3)
            term += u_material.diffuse * MAP_DIFFUSE * factor * u_lights[i].diffuse * max(-NdotL, 0.0);
#endif
#endif
#ifdef HAS_SPECULAR
#if defined(MISTAKE_SPECULAR_NOT_GATED) || (defined(SPECULAR_UNGATED) && !defined(MISTAKE_SPECULAR_GATED)) || \
    defined(TERMS_ONLY)
        {
#else
        if (NdotL > 0.0) {
#endif
#ifdef SPECULAR_PHONG
#ifdef MISTAKE_REFLECT_SIGN
            vec3 R = L - 2.0 * NdotL * N;
#else
            vec3 R = -L + 2.0 * NdotL * N;
#endif
            float cos_beta = dot(R, V);
#else
#ifdef MISTAKE_HALF_NOT_NORMALIZED
            vec3 H = L + V;
#else
            vec3 H = safe_normalize(L + V);
#endif
            float cos_beta = dot(N, H);
#endif
#if defined(MISTAKE_NO_CLAMP_SPECULAR)
            specular += factor * u_lights[i].specular * pow(cos_beta, u_material.shininess);
#elif defined(MISTAKE_SHININESS_IGNORED)
            specular += factor * u_lights[i].specular * max(cos_beta, 0.0);
#elif defined(MISTAKE_HALF_NOT_NORMALIZED)  // N.H up to 2: x^s kept finite, it saturates anyway
            specular += factor * u_lights[i].specular * min(safe_pow(max(cos_beta, 0.0), u_material.shininess), 1e6);
#else
            specular += factor * u_lights[i].specular * safe_pow(max(cos_beta, 0.0), u_material.shininess);
#endif
#ifdef TERMS_ONLY
#ifdef SPECULAR_UNGATED
            bool gate = true;  // ungated: the reference's own specular everywhere
#else
            bool gate = NdotL > 0.0;
#endif
            if (i == u_term_light) {
                vec3 k = u_material.specular * MAP_SPECULAR * factor * u_lights[i].specular;
                if ((u_term_kind == 2 && gate) || (u_term_kind == 4 && !gate))
                    term += k * safe_pow(max(cos_beta, 0.0), u_material.shininess);
                if (u_term_kind == 5 && gate)  // signed: negative where an unclamped pow() is undefined
                    term += k * cos_beta;
                if (u_term_kind == 6 && gate)
                    term += k * safe_pow(max(cos_beta, 0.0), 4.0 * u_material.shininess);
            }
#endif
        }
#endif
    }
#endif
#if defined(TERMS_ONLY) && defined(HAS_AMBIENT)
    if (u_term_kind == 0) term = u_material.ambient * MAP_AMBIENT * ambient;
#endif
#ifdef TERMS_ONLY
    return term;  // one term, unclamped
#endif
    vec3 colour = vec3(0.0);
#ifdef HAS_AMBIENT
    colour += u_material.ambient * MAP_AMBIENT * ambient;
#endif
#ifdef HAS_DIFFUSE
    colour += u_material.diffuse * MAP_DIFFUSE * diffuse;
#endif
#if defined(HAS_SPECULAR) && defined(HAS_DIFFUSE) && defined(MISTAKE_SPECULAR_DIFFUSE_COLOUR)
    colour += u_material.diffuse * MAP_DIFFUSE * specular;
#elif defined(HAS_SPECULAR)
    colour += u_material.specular * MAP_SPECULAR * specular;
#endif
#ifdef CLAMP_AFTER_INTERPOLATION
    return colour;  // per-vertex shading variant: the fragment stage (or an 8-bit framebuffer) clamps
#else
    return clamp(colour, 0.0, 1.0);
#endif
}
