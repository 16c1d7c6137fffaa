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
    vec3 N = normalize(vs_normal_ws);
    vec3 V = normalize(camera.eye_position - vs_position_ws);

    vec3 color = global_ambient_color * material.ambient;
    for (int i = 0; i < lights_count; i++) {
        vec3 to_light = lights[i].position.xyz - vs_position_ws * lights[i].position.w;
        vec3 L = normalize(to_light);

        float attenuation = 1.0;
        if (lights[i].position.w != 0.0) {
            float d = length(to_light);
            attenuation = 1.0 / (lights[i].atten_constant + lights[i].atten_linear * d + lights[i].atten_quadratic * d * d);
        }

        // the spot cone only limits diffuse and specular light
        float spot = 1.0;
        if (lights[i].spot_cos_cutoff != -1.0) {
            float cos_angle = dot(-L, lights[i].spot_direction);
            if (cos_angle > lights[i].spot_cos_cutoff)
                spot = pow(cos_angle, lights[i].spot_exponent);
            else
                spot = 0.0;
        }

        float NdotL = dot(N, L);
        vec3 H = normalize(L + V);
        float NdotH = max(dot(N, H), 0.0);

        vec3 ambient = lights[i].ambient * material.ambient;
        vec3 diffuse = lights[i].diffuse * material.diffuse * NdotL;
        vec3 specular = NdotL > 0.0 ? lights[i].specular * material.specular * pow(NdotH, material.shininess) : vec3(0.0);

        color += attenuation * (ambient + spot * (diffuse + specular));
    }

    final_color = vec4(color, 1.0);
}
