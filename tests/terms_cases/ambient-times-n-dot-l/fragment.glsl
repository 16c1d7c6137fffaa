#version 430 core

// Several lights: directional (w = 0), point and spot (w = 1), all summed + global ambient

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

    vec3 ambient = global_ambient_color;
    vec3 diffuse = vec3(0.0);
    vec3 specular = vec3(0.0);

    for (int i = 0; i < lights_count; i++) {
        vec3 L;
        float att = 1.0;
        if (lights[i].position.w == 0.0) {
            L = lights[i].position.xyz;
        } else {
            vec3 to_light = lights[i].position.xyz - vs_position_ws;
            float d = length(to_light);
            L = to_light / d;
            att = 1.0 / (lights[i].atten_constant + lights[i].atten_linear * d + lights[i].atten_quadratic * d * d);
        }

        ambient += att * lights[i].ambient * max(dot(N, L), 0.0);  // the mistake: ambient scaled by N.L

        if (lights[i].spot_cos_cutoff != -1.0) {
            float spot_cos = dot(-L, lights[i].spot_direction);
            att *= spot_cos > lights[i].spot_cos_cutoff ? pow(spot_cos, lights[i].spot_exponent) : 0.0;
        }

        float NdotL = dot(N, L);
        if (NdotL > 0.0) {
            diffuse += att * NdotL * lights[i].diffuse;
            vec3 H = normalize(L + V);
            specular += att * pow(max(dot(N, H), 0.0), material.shininess) * lights[i].specular;
        }
    }

    vec3 color = material.ambient * ambient + material.diffuse * diffuse + material.specular * specular;
    final_color = vec4(clamp(color, 0.0, 1.0), 1.0);
}
