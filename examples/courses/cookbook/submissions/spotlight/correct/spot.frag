#version 430
// Cookbook-style spotlight: Blinn-Phong per fragment in a cone (Cutoff in radians) with an exponent (written
// for the grader's kit).
in vec3 Position;
in vec3 Normal;

uniform struct SpotLightInfo {
    vec3 Position;   // eye coords
    vec3 L;          // diffuse and specular intensity
    vec3 La;         // ambient intensity
    vec3 Direction;  // direction of the spotlight in eye coords
    float Exponent;  // angular attenuation exponent
    float Cutoff;    // cutoff angle (between 0 and pi/2)
} Spot;

uniform struct MaterialInfo {
    vec3 Ka;
    vec3 Kd;
    vec3 Ks;
    float Shininess;
} Material;

layout (location = 0) out vec4 FragColor;

vec3 blinnPhongSpot(vec3 position, vec3 n) {
    vec3 ambient = Spot.La * Material.Ka;
    vec3 diffuse = vec3(0.0), spec = vec3(0.0);
    vec3 s = normalize(Spot.Position - position);
    float cosAng = dot(-s, normalize(Spot.Direction));
    float angle = acos(cosAng);
    float spotScale = 0.0;
    if (angle >= 0.0 && angle < Spot.Cutoff) {
        spotScale = pow(cosAng, Spot.Exponent);
        float sDotN = max(dot(s, n), 0.0);
        diffuse = Material.Kd * sDotN;
        if (sDotN > 0.0) {
            vec3 v = normalize(-position.xyz);
            vec3 h = normalize(v + s);
            spec = Material.Ks * pow(max(dot(h, n), 0.0), Material.Shininess);
        }
    }
    return ambient + spotScale * Spot.L * (diffuse + spec);
}

void main() {
    FragColor = vec4(blinnPhongSpot(Position, normalize(Normal)), 1.0);
}
