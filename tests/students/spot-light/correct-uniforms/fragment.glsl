#version 330 core

// Spot light: lit inside the cone dot(-L, D) > cos(cutoff), falloff dot^exponent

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
uniform Light u_lights[8];
uniform Material u_material;

in vec3 eye_position;
in vec3 eye_normal;

out vec4 frag_color;

float spot_factor(Light light, vec3 l)
{
    float c = dot(-l, light.spot_direction);
    if (c <= light.spot_cos_cutoff)
        return 0.0;
    return pow(c, light.spot_exponent);
}

void main()
{
    vec3 n = normalize(eye_normal);
    vec3 v = normalize(-eye_position);

    Light light = u_lights[0];
    vec3 light_vec = light.position.xyz - eye_position;
    float dist = length(light_vec);
    vec3 l = light_vec / dist;
    float att = 1.0 / dot(light.attenuation, vec3(1.0, dist, dist * dist));
    float spot = spot_factor(light, l);

    float lambert = max(dot(n, l), 0.0);
    vec3 r = reflect(-l, n);
    vec3 h = normalize(l + v);
    float spec = lambert > 0.0 ? pow(max(dot(n, h), 0.0), u_material.shininess) : 0.0;

    vec3 color = u_global_ambient * u_material.ambient
               + att * light.ambient * u_material.ambient
               + att * spot * (lambert * light.diffuse * u_material.diffuse
                               + spec * light.specular * u_material.specular);
    frag_color = vec4(color, 1.0);
}
