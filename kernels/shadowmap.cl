// Shadow maps (slides 39-41): the scene is pseudo-rendered from each light into a depth buffer;
// a point is in shadow when it lies farther from the light than the depth stored for its
// direction. Point lights get a cube of six 90 degree maps, directional lights one orthographic
// map over the scene's bounds (kernels/raster.cl renders them, clrender/raster.py sets them up).
//
// Each texel stores the depth of the nearest surface along the map's axis (world units; +inf
// where nothing was drawn). A surface compares its own depth less a bias, in units of the world
// size of one texel at that depth: a constant part plus a slope-scaled part times tan(angle of
// incidence), because a texel covers a patch of the surface whose depth varies by about that much
// across it (shadow acne, self-shadowing stripes, when the bias is too small). Percentage-closer filtering averages (2 r + 1)^2 comparisons.
// requires: types.cl

typedef struct {
    float4 m[4];    // rows of world -> map clip space: x / w, y / w in texels (row 0 at the top), z, w
    int4 info;      // x: first depth texel, y: resolution (square), z: 1 orthographic / 0 perspective
    float4 params;  // x: constant bias, y: slope bias (both in texels), z: PCF radius (texels), w: texel size per unit depth
} ShadowMap;

// Fraction of the (2 r + 1)^2 comparisons around p's texel that find p lit.
float shadow_map_lit(__global const ShadowMap* sm, __global const float* depth, float3 p, float3 ng, float3 wi) {
    float4 ph = (float4)(p, 1.0f);
    float x = dot(sm->m[0], ph), y = dot(sm->m[1], ph), z = dot(sm->m[2], ph), w = dot(sm->m[3], ph);
    bool ortho = sm->info.z != 0;
    float v = ortho ? z : w;  // p's depth along the map's axis
    if (!(w > 0.0f)) return 1.0f;
    x /= w;
    y /= w;
    int res = sm->info.y;
    float cos_t = fabs(dot(ng, wi));
    float tan_t = fmin(sqrt(fmax(1.0f - cos_t * cos_t, 0.0f)) / fmax(cos_t, 1e-4f), 10.0f);
    float texel = sm->params.w * (ortho ? 1.0f : v);
    float bias = texel * (sm->params.x + sm->params.y * tan_t);
    int r = (int)sm->params.z;
    int cx = (int)floor(x), cy = (int)floor(y);
    float lit = 0.0f;
    for (int dy = -r; dy <= r; ++dy) {
        for (int dx = -r; dx <= r; ++dx) {
            int ix = cx + dx, iy = cy + dy;
            if (ix < 0 || iy < 0 || ix >= res || iy >= res) {
                // Beyond an orthographic map's box there is nothing that could cast a shadow (an
                // infinite plane's own points do not shadow it); a cube face's edge: its neighbour.
                if (ortho) {
                    lit += 1.0f;
                    continue;
                }
                ix = clamp(ix, 0, res - 1);
                iy = clamp(iy, 0, res - 1);
            }
            float stored = depth[sm->info.x + iy * res + ix];
            lit += (v - bias <= stored) ? 1.0f : 0.0f;
        }
    }
    return lit / (float)((2 * r + 1) * (2 * r + 1));
}

// Visibility of light `light` from p: its maps are maps[first .. first + count) with (first,
// count) = light_shadow[2 light ..]; six maps are a cube around the light at lpos (faces +x, -x,
// +y, -y, +z, -z), one is a single map. Lights without maps are unshadowed.
float shadow_visibility_maps(__global const ShadowMap* maps, __global const float* depth,
                             __global const int* light_shadow, int light, float3 p, float3 ng, float3 wi, float3 lpos) {
    int first = light_shadow[2 * light], count = light_shadow[2 * light + 1];
    if (first < 0 || count <= 0) return 1.0f;
    int k = 0;
    if (count == 6) {
        float3 d = p - lpos, a = fabs(d);
        k = a.x >= a.y && a.x >= a.z ? (d.x >= 0.0f ? 0 : 1) : (a.y >= a.z ? (d.y >= 0.0f ? 2 : 3) : (d.z >= 0.0f ? 4 : 5));
    }
    return shadow_map_lit(&maps[first + k], depth, p, ng, wi);
}
