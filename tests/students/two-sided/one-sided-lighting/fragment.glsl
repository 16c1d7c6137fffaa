#version 430 core

// Written for the lecture's one-sided lighting: every face lit with its own normal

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

in VertexData {
    vec3 position_ws;
    vec3 normal_ws;
} in_data;

layout(location = 0) out vec4 final_color;

vec3 phong(vec3 P, vec3 N)
{
    vec3 V = normalize(camera.eye_position - P);
    vec3 color = material.ambient * global_ambient_color;
    for (int i = 0; i < lights_count; i++) {
        PhongLight light = lights[i];
        vec3 L = light.position.xyz;
        float attenuation = 1.0;
        if (light.position.w != 0.0) {
            vec3 to_light = light.position.xyz - P;
            float d = length(to_light);
            L = to_light / d;
            attenuation = 1.0 / (light.atten_constant + light.atten_linear * d + light.atten_quadratic * d * d);
        }
        float NdotL = dot(N, L);
        vec3 c = material.ambient * light.ambient;
        if (NdotL > 0.0) {
            vec3 H = normalize(L + V);
            c += material.diffuse * light.diffuse * NdotL;
            c += material.specular * light.specular * pow(max(dot(N, H), 0.0), material.shininess);
        }
        color += attenuation * c;
    }
    return color;
}

void main()
{
    vec3 N = normalize(in_data.normal_ws);
    final_color = vec4(phong(in_data.position_ws, N), 1.0);
}
