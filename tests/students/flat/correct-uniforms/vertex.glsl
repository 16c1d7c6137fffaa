#version 330 core

layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;

uniform mat4 u_model_view;
uniform mat4 u_projection;
uniform mat3 u_normal_matrix;
uniform vec3 u_global_ambient;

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

flat out vec4 color;

void main()
{
    vec3 normal_eye = normalize(u_normal_matrix * normal);
    vec3 light_dir = u_lights[0].position.xyz;

    float cos_alpha = dot(light_dir, normal_eye);
    if (cos_alpha < 0.0)
        cos_alpha = 0.0;

    vec3 I = u_material.ambient * (u_global_ambient + u_lights[0].ambient)
           + cos_alpha * u_material.diffuse * u_lights[0].diffuse;
    color = vec4(I, 1.0);

    gl_Position = u_projection * u_model_view * vec4(position, 1.0);
}
