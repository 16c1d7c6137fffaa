#version 330 core

struct Light {
    vec4 position;
    vec3 ambient;
    vec3 diffuse;
    vec3 specular;
    vec3 spot_direction;
    float spot_cos_cutoff;
    float spot_exponent;
    vec3 attenuation;
};

struct Material {
    vec3 ambient;
    vec3 diffuse;
    vec3 specular;
    float shininess;
};

uniform vec3 u_global_ambient;
uniform int u_light_count;
uniform Light u_lights[8];
uniform Material u_material;

in vec3 eye_position;
in vec3 eye_normal;

out vec4 frag_color;

vec3 shade_light(Light light, vec3 P, vec3 N, vec3 V)
{
    vec3 L = light.position.xyz - light.position.w * P;
    float d = length(L);
    if (light.position.w > 0.5)
        L = L / d;  // directional lights hand over a unit vector already

    float attenuation = 1.0;
    if (light.position.w > 0.5)
        attenuation = 1.0 / (light.attenuation.x + light.attenuation.y * d + light.attenuation.z * d * d);

    float spot = 1.0;
    if (light.spot_cos_cutoff > -1.0) {
        float c = max(dot(-L, light.spot_direction), 0.0);
        spot = (c > light.spot_cos_cutoff) ? pow(c, light.spot_exponent) : 0.0;
    }

    float diff = max(dot(N, L), 0.0);
    vec3 R = reflect(-L, N);
    vec3 H = normalize(L + V);
    float spec = (diff > 0.0) ? pow(max(dot(N, H), 0.0), u_material.shininess) : 0.0;

    return attenuation * (light.ambient * u_material.ambient
                          + spot * (diff * light.diffuse * u_material.diffuse
                                    + spec * light.specular * u_material.specular));
}

void main()
{
    vec3 N = normalize(eye_normal);
    vec3 V = normalize(-eye_position);

    vec3 color = u_global_ambient * u_material.ambient;
    for (int i = 0; i < u_light_count; ++i)
        color += shade_light(u_lights[i], eye_position, N, V);

    frag_color = vec4(color, 1.0);
}
