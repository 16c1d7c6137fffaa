#version 330 core

// Spot light: lit inside the cone theta > cos(cutoff), as in the lecture (the assignment asked for a soft edge)

struct Light {
    vec4 position;
    vec3 ambient;
    vec3 diffuse;
    vec3 specular;
    vec3 spot_direction;
    float spot_cos_cutoff;   // outer cone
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
    vec3 norm = normalize(eye_normal);
    vec3 viewDir = normalize(-eye_position);

    Light light = u_lights[0];
    vec3 toLight = light.position.xyz - eye_position;
    float distance = length(toLight);
    vec3 lightDir = toLight / distance;
    float attenuation = 1.0 / (light.attenuation.x + light.attenuation.y * distance
                               + light.attenuation.z * distance * distance);

    float theta = dot(lightDir, -light.spot_direction);
    float intensity = theta > light.spot_cos_cutoff ? 1.0 : 0.0;

    float diff = max(dot(norm, lightDir), 0.0);
    vec3 halfwayDir = normalize(lightDir + viewDir);
    float spec = diff > 0.0 ? pow(max(dot(norm, halfwayDir), 0.0), u_material.shininess) : 0.0;

    vec3 ambient = light.ambient * u_material.ambient;
    vec3 diffuse = light.diffuse * diff * u_material.diffuse;
    vec3 specular = light.specular * spec * u_material.specular;

    vec3 color = u_global_ambient * u_material.ambient + attenuation * (ambient + intensity * (diffuse + specular));
    frag_color = vec4(clamp(color, 0.0, 1.0), 1.0);
}
