#version 330 core

// Ambient term: I = Ka * (global ambient + ambient of every light)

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

out vec4 frag_color;

void main()
{
    vec3 la = u_global_ambient;
    for (int i = 0; i < u_light_count; ++i)
        la += u_lights[i].ambient;
    frag_color = vec4(clamp(u_material.ambient * la, 0.0, 1.0), 1.0);
}
