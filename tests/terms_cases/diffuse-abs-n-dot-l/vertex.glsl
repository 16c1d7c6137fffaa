#version 330 core

layout(location = 0) in vec4 position;
layout(location = 1) in vec3 normal;

uniform mat4 u_model_view;
uniform mat4 u_projection;
uniform mat3 u_normal_matrix;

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

uniform Light u_lights[8];
uniform Material u_material;

out vec3 v_color;

void main()
{
    // everything in eye space
    vec3 n = normalize(u_normal_matrix * normal);
    vec3 l = u_lights[0].position.xyz;
    float diff = abs(dot(n, l));   // "two-sided" by abs(): the far side is lit as well
    v_color = diff * u_material.diffuse * u_lights[0].diffuse;
    gl_Position = u_projection * u_model_view * position;
}
