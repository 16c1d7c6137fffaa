#version 330 core

layout(location = 0) in vec4 position;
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

out vec3 v_color;

void main()
{
    vec3 p = vec3(u_model_view * position);
    vec3 n = normalize(u_normal_matrix * normal);
    vec3 l = u_lights[0].position.xyz;
    vec3 v = normalize(-p);
    vec3 h = normalize(l + v);

    float diffuse_factor = max(dot(n, l), 0.0);
    float specular_factor = 0.0;
    if (diffuse_factor > 0.0)
        specular_factor = pow(max(dot(n, h), 0.0), u_material.shininess);

    vec3 ambient = u_material.ambient * (u_global_ambient + u_lights[0].ambient);
    vec3 diffuse = u_material.diffuse * u_lights[0].diffuse * diffuse_factor;
    vec3 specular = u_material.specular * u_lights[0].specular * specular_factor;
    v_color = min(ambient + diffuse + specular, 1.0);

    gl_Position = u_projection * u_model_view * position;
}
