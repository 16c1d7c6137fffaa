#version 330 core

// Blinn-Phong per fragment; like the tutorials, the specular term is not gated by N.L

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
    vec3 norm = normalize(v_normal);
    vec3 lightDir = u_lights[0].position.xyz;
    vec3 viewDir = normalize(-v_pos);
    vec3 halfwayDir = normalize(lightDir + viewDir);

    vec3 ambient = u_material.ambient * (u_global_ambient + u_lights[0].ambient);
    vec3 diffuse = max(dot(norm, lightDir), 0.0) * u_material.diffuse * u_lights[0].diffuse;
    vec3 specular = pow(max(dot(norm, halfwayDir), 0.0), u_material.shininess) * u_material.specular * u_lights[0].specular;

    frag_color = vec4(clamp(ambient + diffuse + specular, 0.0, 1.0), 1.0);
}
