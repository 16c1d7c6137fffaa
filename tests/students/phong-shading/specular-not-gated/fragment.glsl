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
uniform Light u_lights[8];
uniform Material u_material;

in vec3 v_pos;
in vec3 v_normal;

out vec4 frag_color;

void main()
{
    vec3 N = normalize(v_normal);
    vec3 L = u_lights[0].position.xyz;
    vec3 E = normalize(-v_pos);
    vec3 H = normalize(L + E);

    float diff = max(dot(N, L), 0.0);
    float spec = pow(max(dot(N, H), 0.0), u_material.shininess);

    vec3 I = u_material.ambient * (u_global_ambient + u_lights[0].ambient)
           + diff * u_material.diffuse * u_lights[0].diffuse
           + spec * u_material.specular * u_lights[0].specular;

    frag_color = vec4(clamp(I, 0.0, 1.0), 1.0);
}
