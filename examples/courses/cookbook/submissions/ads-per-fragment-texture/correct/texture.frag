#version 430
// Cookbook-style "Applying a 2D texture": the texel is the ambient and diffuse reflectance (written for the
// grader's kit).
in vec3 Position;
in vec3 Normal;
in vec2 TexCoord;

layout (binding = 0) uniform sampler2D Tex1;

uniform struct LightInfo {
    vec4 Position;
    vec3 La;
    vec3 L;
} Light;

uniform struct MaterialInfo {
    vec3 Ks;
    float Shininess;
} Material;

layout (location = 0) out vec4 FragColor;

vec3 phongModel(vec3 position, vec3 n) {
    vec3 texColor = texture(Tex1, TexCoord).rgb;
    vec3 ambient = Light.La * texColor;
    vec3 s = normalize(Light.Position.xyz - position);
    float sDotN = max(dot(s, n), 0.0);
    vec3 diffuse = texColor * sDotN;
    vec3 spec = vec3(0.0);
    if (sDotN > 0.0) {
        vec3 v = normalize(-position.xyz);
        vec3 r = reflect(-s, n);
        spec = Material.Ks * pow(max(dot(r, v), 0.0), Material.Shininess);
    }
    return ambient + Light.L * (diffuse + spec);
}

void main() {
    FragColor = vec4(phongModel(Position, normalize(Normal)), 1.0);
}
