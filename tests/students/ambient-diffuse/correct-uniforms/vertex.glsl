#version 330 core

layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;

uniform mat4 u_model_view;
uniform mat4 u_projection;
uniform mat3 u_normal_matrix;

uniform vec3 u_global_ambient;
uniform int u_light_count;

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
uniform Light u_lights[8];

struct Material {
    vec3 ambient;
    vec3 diffuse;
    vec3 specular;
    float shininess;
};
uniform Material u_material;

out vec3 gouraud_color;

vec3 ambient_diffuse(Light light, vec3 n)
{
    vec3 l = light.position.xyz;   // directional, eye space
    float lambert = max(dot(n, l), 0.0);
    return u_material.ambient * light.ambient + lambert * u_material.diffuse * light.diffuse;
}

void main()
{
    vec3 n = normalize(u_normal_matrix * normal);
    vec3 c = u_material.ambient * u_global_ambient;
    for (int i = 0; i < u_light_count; i++)
        c += ambient_diffuse(u_lights[i], n);
    gouraud_color = clamp(c, 0.0, 1.0);
    gl_Position = u_projection * (u_model_view * vec4(position, 1.0));
}
