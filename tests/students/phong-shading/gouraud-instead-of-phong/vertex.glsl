#version 330 core

layout(location = 0) in vec3 position;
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

uniform vec3 u_global_ambient;
uniform Light u_lights[8];
uniform Material u_material;

out vec3 v_color;

void main()
{
    vec4 pos = u_model_view * vec4(position, 1.0);
    vec3 N = normalize(u_normal_matrix * normal);
    vec3 L = normalize(u_lights[0].position.xyz);
    vec3 E = normalize(-pos.xyz);
    vec3 H = normalize(L + E);

    float diff = max(dot(N, L), 0.0);
    float spec = 0.0;
    if (diff > 0.0)
        spec = pow(max(dot(N, H), 0.0), u_material.shininess);

    v_color = u_material.ambient * (u_global_ambient + u_lights[0].ambient)
            + diff * u_material.diffuse * u_lights[0].diffuse
            + spec * u_material.specular * u_lights[0].specular;

    gl_Position = u_projection * pos;
}
