// Reference lighting of the PV227 lecture, world space, lab-framework conventions.
// Switched by #defines derived from the scene's effects (see grader/shaders.py):
//   HAS_AMBIENT HAS_DIFFUSE HAS_SPECULAR SPECULAR_BLINN_PHONG|SPECULAR_PHONG
//   HAS_POSITIONAL HAS_SPOT HAS_ATTENUATION LIGHT_COUNT=n
// Nothing here relies on what GLSL leaves undefined: pow(0, 0), pow(x < 0, y), normalize(0),
// normalize of an overflowing vector, inversesqrt(0).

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

vec3 shade(vec3 P, vec3 N) {
    vec3 ambient = u_global_ambient;
    vec3 diffuse = vec3(0.0);
    vec3 specular = vec3(0.0);
#if LIGHT_COUNT > 0
    vec3 V = safe_normalize(u_eye_position - P);
    for (int i = 0; i < LIGHT_COUNT; ++i) {
#ifdef HAS_POSITIONAL
        vec3 to_light = u_lights[i].position.xyz - P * u_lights[i].position.w;
#else
        vec3 to_light = u_lights[i].position.xyz;
#endif
        vec3 L = safe_normalize(to_light);
        float factor = 1.0;  // attenuation: ambient, diffuse, specular
#ifdef HAS_ATTENUATION
        if (u_lights[i].position.w != 0.0) {
            float d = safe_length(to_light);
            vec3 k = u_lights[i].attenuation;
            float denom = k.x + k.y * d + k.z * d * d;
            factor = 1.0 / max(denom, 1e-30);
        }
#endif
#ifdef HAS_AMBIENT
        ambient += factor * u_lights[i].ambient;
#endif
#ifdef HAS_SPOT
        if (u_lights[i].spot_cos_cutoff > -1.0) {  // spot: scales diffuse and specular, not ambient
            float c = dot(-L, safe_normalize(u_lights[i].spot_direction));
            factor *= c > u_lights[i].spot_cos_cutoff ? safe_pow(c, u_lights[i].spot_exponent) : 0.0;
        }
#endif
        float NdotL = dot(N, L);
#ifdef HAS_DIFFUSE
        diffuse += factor * u_lights[i].diffuse * max(NdotL, 0.0);
#endif
#ifdef HAS_SPECULAR
        if (NdotL > 0.0) {
#ifdef SPECULAR_PHONG
            vec3 R = -L + 2.0 * NdotL * N;
            float cos_beta = dot(R, V);
#else
            vec3 H = safe_normalize(L + V);
            float cos_beta = dot(N, H);
#endif
            specular += factor * u_lights[i].specular * safe_pow(max(cos_beta, 0.0), u_material.shininess);
        }
#endif
    }
#endif
    vec3 colour = vec3(0.0);
#ifdef HAS_AMBIENT
    colour += u_material.ambient * ambient;
#endif
#ifdef HAS_DIFFUSE
    colour += u_material.diffuse * diffuse;
#endif
#ifdef HAS_SPECULAR
    colour += u_material.specular * specular;
#endif
    return clamp(colour, 0.0, 1.0);
}
