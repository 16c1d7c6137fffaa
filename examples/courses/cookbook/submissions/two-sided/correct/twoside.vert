#version 430
// Cookbook-style two-sided shading, per vertex (written for the grader's kit).
layout (location = 0) in vec3 VertexPosition;
layout (location = 1) in vec3 VertexNormal;

out vec3 FrontColor;
out vec3 BackColor;

uniform struct LightInfo {
    vec4 Position;
    vec3 La;
    vec3 L;
} Light;

uniform struct MaterialInfo {
    vec3 Ka;
    vec3 Kd;
    vec3 Ks;
    float Shininess;
} Material;

uniform mat4 ModelViewMatrix;
uniform mat3 NormalMatrix;
uniform mat4 MVP;

vec3 phongModel(vec3 position, vec3 n) {
    vec3 ambient = Light.La * Material.Ka;
    vec3 s = normalize(Light.Position.xyz - position);
    float sDotN = max(dot(s, n), 0.0);
    vec3 diffuse = Material.Kd * sDotN;
    vec3 spec = vec3(0.0);
    if (sDotN > 0.0) {
        vec3 v = normalize(-position.xyz);
        vec3 r = reflect(-s, n);
        spec = Material.Ks * pow(max(dot(r, v), 0.0), Material.Shininess);
    }
    return ambient + Light.L * (diffuse + spec);
}

void main() {
    vec3 tnorm = normalize(NormalMatrix * VertexNormal);
    vec3 camCoords = (ModelViewMatrix * vec4(VertexPosition, 1.0)).xyz;
    FrontColor = phongModel(camCoords, tnorm);
    BackColor = phongModel(camCoords, -tnorm);
    gl_Position = MVP * vec4(VertexPosition, 1.0);
}
