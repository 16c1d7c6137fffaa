#version 330 core

// Two-sided shading (OpenGL 4 Shading Language Cookbook style): flip the normal on back faces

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

vec3 ads(vec3 pos, vec3 n)
{
    Light light = u_lights[0];
    vec3 s;
    float att = 1.0;
    if (light.position.w == 0.0) {
        s = light.position.xyz;
    } else {
        vec3 d = light.position.xyz - pos;
        float dist = length(d);
        s = d / dist;
        att = 1.0 / dot(light.attenuation, vec3(1.0, dist, dist * dist));
    }
    vec3 v = normalize(-pos);
    vec3 h = normalize(v + s);
    float sDotN = max(dot(s, n), 0.0);
    vec3 spec = vec3(0.0);
    if (sDotN > 0.0)
        spec = light.specular * u_material.specular * pow(max(dot(h, n), 0.0), u_material.shininess);
    return u_global_ambient * u_material.ambient
         + att * (light.ambient * u_material.ambient + light.diffuse * u_material.diffuse * sDotN + spec);
}

void main()
{
    vec3 n = normalize(v_normal);
    if (!gl_FrontFacing)
        n = -n;
    frag_color = vec4(clamp(ads(v_pos, n), 0.0, 1.0), 1.0);
}
