#version 330 core
// Second pass for tests and measurements: which face (and which of the two side-by-side meshes)
// each pixel shows.  Written to an RGBA32F target: r = face index + 1 (0 = background), g = slot.

uniform float u_slot;        // 0 = reference (left, or the only mesh), 1 = test (right)

flat in vec3 v_normal;
flat in float v_face;
in float v_value;

out vec4 f_id;

void main() {
    f_id = vec4(v_face + 1.0, u_slot, 0.0, 1.0);
}
