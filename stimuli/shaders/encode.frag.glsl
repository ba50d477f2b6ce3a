#version 330 core
// Linear luminance -> display codes (stimuli/transfer.py documents the arithmetic and mirrors it in
// numpy, encode_codes()).  Per channel:
//   c0 = largest code whose luminance <= L: for a gamma transfer floor(N * L^(1/gamma)) (float32
//        rounding can move an L within ~1e-6 of a code's luminance to the neighbouring code); for a
//        calibration, a binary search in the luminance table started from the bracket an index
//        texture gives (c0 at luminance i/M on a grid of M cells)
//   t  = (L - lum(c0)) / (lum(c0 + 1) - lum(c0))
//   dithered:      code = c0 + (t > d),  d = 8x8 Bayer threshold at this pixel
//   not dithered:  gamma: code = round(N * L^(1/gamma)); calibration: code = c0 + (t >= 0.5)
//   float output:  gamma: L^(1/gamma); calibration: (c0 + t) / N
//
// The renderer's configuration is fixed when it is built, so it is compiled in (llvmpipe executes
// both sides of a branch): the renderer inserts, after the #version line, some of
//   #define TRANSFER_GAMMA      (else: calibration table)
//   #define DITHER
//   #define FLOAT_OUTPUT        (unquantised output; u_max_code unused)
//   #define GREY                (encode the red channel only and copy it: luminance frames)

uniform sampler2D u_linear;  // RGBA32F linear light, same size as the output
uniform sampler2D u_dither;  // 8x8 R32F thresholds in (0, 1)
uniform sampler2D u_table;   // (N + 1, 1) R32F normalised luminance of every code
uniform sampler2D u_index;   // (M + 1, 1) R32F: c0 for luminance i / M (largest code with table <= i / M, <= N - 1)
uniform int u_max_code;      // N = 255 or 1023
uniform float u_gamma;

out vec4 f_out;

int lower_code(float lum, int n) {
    // Bracket from the index, one cell of margin on each side against rounding of lum * M:
    // table[lo] <= lum < table[hi] (or hi == n when lum >= 1).
    int m = textureSize(u_index, 0).x - 1;
    int cell = int(floor(lum * float(m)));
    int lo = int(texelFetch(u_index, ivec2(clamp(cell - 1, 0, m), 0), 0).r);
    int hi = min(int(texelFetch(u_index, ivec2(clamp(cell + 2, 0, m), 0), 0).r) + 1, n);
    for (int i = 0; i < 16; ++i) {
        if (hi - lo <= 1) break;
        int mid = (lo + hi) / 2;
        if (texelFetch(u_table, ivec2(mid, 0), 0).r <= lum) lo = mid; else hi = mid;
    }
    return lo;
}

float encode(float lum, float d) {
    lum = clamp(lum, 0.0, 1.0);
#if defined(TRANSFER_GAMMA) && (defined(FLOAT_OUTPUT) || !defined(DITHER))
    float e = pow(lum, 1.0 / u_gamma);
  #if defined(FLOAT_OUTPUT)
    return e;
  #else
    return floor(float(u_max_code) * e + 0.5) / float(u_max_code);
  #endif
#elif defined(TRANSFER_GAMMA)
    // Dithered gamma: analytic bracket, no texture look-ups.
    float n = float(u_max_code);
    float c0 = min(floor(n * pow(lum, 1.0 / u_gamma)), n - 1.0);
    float l0 = pow(c0 / n, u_gamma);
    float l1 = pow((c0 + 1.0) / n, u_gamma);
    float t = clamp((lum - l0) / (l1 - l0), 0.0, 1.0);
    return (c0 + float(t > d)) / n;
#else
    int n = textureSize(u_table, 0).x - 1;
    int c0 = lower_code(lum, n);
    float l0 = texelFetch(u_table, ivec2(c0, 0), 0).r;
    float l1 = texelFetch(u_table, ivec2(c0 + 1, 0), 0).r;
    float t = (lum - l0) / (l1 - l0);
  #if defined(FLOAT_OUTPUT)
    return (float(c0) + clamp(t, 0.0, 1.0)) / float(n);
  #elif defined(DITHER)
    return float(c0 + int(t > d)) / float(u_max_code);
  #else
    return float(c0 + int(t >= 0.5)) / float(u_max_code);
  #endif
#endif
}

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec3 lin = texelFetch(u_linear, p, 0).rgb;
#if defined(DITHER)
    float d = texelFetch(u_dither, p & 7, 0).r;
#else
    float d = 0.5;
#endif
#if defined(GREY)
    float e = encode(lin.r, d);
    f_out = vec4(e, e, e, 1.0);
#else
    f_out = vec4(encode(lin.r, d), encode(lin.g, d), encode(lin.b, d), 1.0);
#endif
}
