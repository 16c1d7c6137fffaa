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
uniform int u_light_count;
uniform Light u_lights[8];
uniform Material u_material;

in vec3 v_pos;
in vec3 v_normal;

out vec4 frag_color;

void main()
{
    vec3 n = normalize(v_normal);
    vec3 v = normalize(-v_pos);

    vec3 result = u_material.ambient * u_global_ambient;
    for (int i = 0; i < u_light_count; i++) {
        vec3 l = u_lights[i].position.xyz;
        vec3 h = normalize(l + v);
        float nl = dot(n, l);
        result += u_material.ambient * u_lights[i].ambient;
        if (nl > 0.0) {
            result += nl * u_material.diffuse * u_lights[i].diffuse;
            result += pow(max(dot(n, h), 0.0), u_material.shininess) * u_material.specular * u_lights[i].specular;
        }
    }
    frag_color = vec4(result, 1.0);
}
