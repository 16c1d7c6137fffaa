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

in vec3 world_position;
in vec3 world_normal;

layout(location = 0) out vec4 final_color;

void main()
{
    vec3 N = normalize(world_normal);
    vec3 V = normalize(camera.eye_position - world_position);
    vec3 L = lights[0].position.xyz;
    vec3 H = normalize(L + V);

    float diffuse = max(dot(N, L), 0.0);
    float specular = 0.0;
    if (dot(N, L) > 0.0)
        specular = pow(max(dot(N, H), 0.0), material.shininess);

    vec3 color = material.ambient * (global_ambient_color + lights[0].ambient)
               + material.diffuse * lights[0].diffuse * diffuse
               + material.specular * lights[0].specular * specular;

    final_color = vec4(min(color, vec3(1.0)), 1.0);
}
