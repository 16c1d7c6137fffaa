#version 430 core

layout(std140, binding = 0) uniform CameraData {
    mat4 projection;
    mat4 projection_inv;
    mat4 view;
    mat4 view_inv;
    mat3 view_it;
    vec3 eye_position;
} camera;

struct PhongLight {
    vec4 position;
    vec3 ambient;
    vec3 diffuse;
    vec3 specular;
    vec3 spot_direction;
    float spot_exponent;
    float spot_cos_cutoff;
    float atten_constant;
    float atten_linear;
    float atten_quadratic;
};

layout(std140, binding = 1) uniform PhongLightsData {
    vec3 global_ambient_color;
    int lights_count;
    PhongLight lights[8];
};

layout(std140, binding = 3) uniform MaterialData {
    vec3 ambient;
    vec3 diffuse;
    float alpha;
    vec3 specular;
    float shininess;
} material;

in vec3 vs_position_ws;
in vec3 vs_normal_ws;

layout(location = 0) out vec4 final_color;

void main()
{
    vec3 N = vs_normal_ws;
    vec3 V = normalize(camera.eye_position - vs_position_ws);

    vec3 color = global_ambient_color * material.ambient;
    for (int i = 0; i < lights_count; i++) {
        PhongLight light = lights[i];

        vec3 L;
        float attenuation = 1.0;
        if (light.position.w == 0.0) {
            L = light.position.xyz;
        } else {
            vec3 to_light = light.position.xyz - vs_position_ws;
            float d = length(to_light);
            L = to_light / d;
            attenuation = 1.0 / (light.atten_constant + light.atten_linear * d + light.atten_quadratic * d * d);
        }

        vec3 H = normalize(L + V);
        float NdotL = max(dot(N, L), 0.0);
        float NdotH = max(dot(N, H), 0.0);
        float spec = NdotL > 0.0 ? pow(NdotH, material.shininess) : 0.0;

        vec3 a = light.ambient * material.ambient;
        vec3 d = light.diffuse * material.diffuse * NdotL;
        vec3 s = light.specular * material.specular * spec;
        color += attenuation * (a + d + s);
    }

    final_color = vec4(color, 1.0);
}
