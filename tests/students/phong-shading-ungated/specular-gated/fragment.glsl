#version 430 core

// Written for the lecture: the specular term only where dot(N, L) > 0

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

void main()
{
    // interpolation shortens the normal -> normalize again
    vec3 N = normalize(in_data.normal_ws);
    vec3 V = normalize(camera.eye_position - in_data.position_ws);

    vec3 color = material.ambient * global_ambient_color;
    for (int i = 0; i < lights_count; i++) {
        vec3 L = lights[i].position.xyz;
        float NdotL = dot(N, L);

        color += material.ambient * lights[i].ambient;
        if (NdotL > 0.0) {
            vec3 H = normalize(L + V);
            color += material.diffuse * lights[i].diffuse * NdotL;
            color += material.specular * lights[i].specular * pow(max(dot(N, H), 0.0), material.shininess);
        }
    }

    final_color = vec4(color, 1.0);
}
