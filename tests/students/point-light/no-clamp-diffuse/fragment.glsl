#version 330 core

// Point light with attenuation 1 / (k0 + k1 d + k2 d^2), eye space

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

void main()
{
    vec3 n = normalize(eye_normal);
    vec3 v = normalize(-eye_position);

    vec3 light_vec = u_lights[0].position.xyz - eye_position;
    float dist = length(light_vec);
    vec3 l = normalize(light_vec);
    vec3 k = u_lights[0].attenuation;
    float att = 1.0 / (k.x + k.y * dist + k.z * dist * dist);

    float n_dot_l = dot(n, l);
    vec3 ambient = u_lights[0].ambient * u_material.ambient;
    vec3 diffuse = u_lights[0].diffuse * u_material.diffuse * n_dot_l;
    vec3 specular = vec3(0.0);
    if (n_dot_l > 0.0) {
        vec3 h = normalize(l + v);
        specular = u_lights[0].specular * u_material.specular * pow(max(dot(n, h), 0.0), u_material.shininess);
    }

    vec3 color = u_global_ambient * u_material.ambient + att * (ambient + diffuse + specular);
    frag_color = vec4(clamp(color, 0.0, 1.0), 1.0);
}
