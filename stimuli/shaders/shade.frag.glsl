#version 330 core
// Linear luminance of a flat-shaded face lit by a white directional light (paper Eq. 1):
//   L = ambient + (1 - ambient) * max(l . n, 0)
// ambient = 0 (the stimuli's default) gives Eq. 1 exactly.  In colour mode the face's colour is
// the colour map at the interpolated per-vertex value, in linear light, times L.

uniform vec3 u_light;        // unit direction towards the light, model space
uniform float u_ambient;     // in [0, 1)
uniform bool u_colour;
uniform sampler2D u_colormap;    // (n, 1) RGBA32F, linear-light colours
uniform vec2 u_value_range;      // values mapped to the ends of the colour map

flat in vec3 v_normal;
flat in float v_face;
in float v_value;

out vec4 f_colour;

void main() {
    float lum = u_ambient + (1.0 - u_ambient) * max(dot(v_normal, u_light), 0.0);
    vec3 rgb = vec3(lum);
    if (u_colour) {
        float span = u_value_range.y - u_value_range.x;
        float t = clamp((v_value - u_value_range.x) / span, 0.0, 1.0);
        float n = float(textureSize(u_colormap, 0).x);
        rgb = texture(u_colormap, vec2((t * (n - 1.0) + 0.5) / n, 0.5)).rgb * lum;
    }
    f_colour = vec4(rgb, 1.0);
}
