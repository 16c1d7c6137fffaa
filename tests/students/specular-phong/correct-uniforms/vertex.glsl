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

out vec3 color;

void main()
{
    vec4 pos_eye = u_model_view * vec4(position, 1.0);
    vec3 n = normalize(u_normal_matrix * normal);
    vec3 l = u_lights[0].position.xyz;
    vec3 e = normalize(-pos_eye.xyz);          // the eye is at the origin in eye space

    float cos_a = max(dot(l, n), 0.0);
    // R = -L + 2 (N.L) N
    vec3 r = -l + 2.0 * dot(n, l) * n;
    float cos_b = max(dot(r, e), 0.0);
    float spec = cos_a > 0.0 ? pow(cos_b, u_material.shininess) : 0.0;

    color = u_material.ambient * (u_global_ambient + u_lights[0].ambient)
          + cos_a * u_material.diffuse * u_lights[0].diffuse
          + spec * u_material.specular * u_lights[0].specular;
    color = clamp(color, vec3(0.0), vec3(1.0));

    gl_Position = u_projection * pos_eye;
}
