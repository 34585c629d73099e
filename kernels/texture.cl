// Texture mapping (slides 43-50 of the notes). A texture is a function texture(s, t) over texture
// space; bitmap textures sample an array of texels, procedural ones compute the value. Every method
// (ray casting, Whitted, path tracing, scanline, hybrid) evaluates textures here, once per surface
// point, so a material's kd, ks, kr and emission may vary over a surface.
//
// Conventions (docs/scene-format.md, "Textures"):
// - A bitmap of C columns and R rows is stored row by row from the BOTTOM row up: texel (c, r) is
//   texels[first + r * C + c], s runs left to right over the columns and t bottom to top over the
//   rows (OpenGL's and OBJ's convention), so the nearest lookup is exactly slide 45's
//   texture[int(s * C)][int(t * R)].
// - The unit square holds the whole image whatever its aspect ratio: an image of C x R texels
//   mapped onto a quad appears undistorted only when the quad's sides have the ratio C / R
//   (slide 46); tiling the texture (scale) keeps that ratio per tile.
// - Coordinates outside [0, 1] wrap: repeat keeps the fractional part (s = 2.67 -> 0.67, and
//   s = -0.25 -> 0.75, slides 49-50), clamp holds the edge, mirror reflects every other tile.
// requires: types.cl

#define TEX_IMAGE 0
#define TEX_CHECKER 1
#define TEX_FAKESPHERE 2
#define TEX_BRICKS 3
#define TEX_NOISE 4
#define TEX_MARBLE 5

#define WRAP_REPEAT 0
#define WRAP_CLAMP 1
#define WRAP_MIRROR 2

#define FILTER_NEAREST 0
#define FILTER_BILINEAR 1

#define UVMAP_UV 0           // the shape's own (s, t): mesh uvs, sphere angles, plane frame
#define UVMAP_PLANAR 1       // (q.x, q.y) of the mapping space: projected along its z axis
#define UVMAP_BOX 2          // planar along the axis the object-space normal points most along
#define UVMAP_CYLINDRICAL 3  // angle about the mapping space's y axis, height along it
#define UVMAP_SPHERICAL 4    // longitude and latitude about the mapping space's centre

// One texture reference: which image or procedure, how (s, t) are wrapped, filtered and
// transformed, and the procedural parameters. Mirrored by TEXTURE_DTYPE in clrender/textures.py.
typedef struct {
    int4 image;     // x: TEX_*, y: first texel, z: columns C, w: rows R (images only)
    int4 mode;      // x: WRAP_*, y: FILTER_*, z: integer parameter (checks, octaves), w: seed
    float4 xform;   // (s, t) = (x u + y v + offset.x, z u + w v + offset.y): scale and rotation
    float4 offset;  // xy: offset; z, w: procedural parameters
    float4 color0;  // procedural colours (linear rgb); w: procedural parameter
    float4 color1;
    float4 factor;  // the value is multiplied by this (rgb)
} Texture;

// Where a shape's (s, t) come from when it is not its own parameterisation: an affine map from
// world space into the mapping space q (the shape's object-space bounding box is [0, 1]^3 there)
// and the object-space normal transform (box mapping picks the face by it).
typedef struct {
    float4 q[3];       // rows of the world -> mapping space affine map
    float4 normal[3];  // rows of the world -> object space normal map (up to scale)
    int4 info;         // x: UVMAP_*; record 0 only: y, z = first sphere and plane entries of prim_uvmap
} UvMap;

// ---------------------------------------------------------------------------- wrapping

// Wrapped texture coordinate in [0, 1].
inline float wrap_coord(float s, int wrap) {
    if (wrap == WRAP_CLAMP) return clamp(s, 0.0f, 1.0f);
    if (wrap == WRAP_MIRROR) {
        float m = s - 2.0f * floor(0.5f * s);  // [0, 2)
        return m > 1.0f ? 2.0f - m : m;
    }
    return s - floor(s);  // repeat: the fractional part, also for negative s
}

// Wrapped texel index in [0, n).
inline int wrap_index(int i, int n, int wrap) {
    if (wrap == WRAP_CLAMP) return clamp(i, 0, n - 1);
    if (wrap == WRAP_MIRROR) {
        int p = 2 * n;
        int k = i % p;
        if (k < 0) k += p;
        return k < n ? k : p - 1 - k;
    }
    int k = i % n;
    return k < 0 ? k + n : k;
}

// wrap_index for the indices image_bilinear computes, which reduce_coord keeps within one
// period outside [0, n) (mirror: two), without the integer division (kernels/path.cl's lanes
// would run sixteen of those one by one); any other index (a NaN coordinate's) is clamped
// into the image.
inline int wrap_index_near(int i, int n, int wrap) {
    if (wrap == WRAP_CLAMP) return clamp(i, 0, n - 1);
    int p = wrap == WRAP_MIRROR ? 2 * n : n;
    int k = i < 0 ? i + p : (i >= p ? i - p : i);
    if (wrap == WRAP_MIRROR) k = k < n ? k : p - 1 - k;
    return clamp(k, 0, n - 1);
}

// Moves s by whole periods of the wrap mode into a small range (the lookup is unchanged), so
// huge coordinates neither overflow the integer texel index nor lose the fraction's bits.
inline float reduce_coord(float s, int wrap) {
    if (wrap == WRAP_CLAMP) return clamp(s, -1.0f, 2.0f);
    if (wrap == WRAP_MIRROR) return s - 2.0f * floor(0.5f * s);
    return s - floor(s);
}

// ---------------------------------------------------------------------------- bitmaps

inline float4 texel_at(__global const float4* texels, int4 img, int c, int r) {
    return texels[img.y + r * img.z + c];
}

// Slide 45: texture(s, t) = texture[int(s * C)][int(t * R)] on the wrapped coordinates (s = 1,
// reachable by clamp and mirror, falls into the last texel).
float4 image_nearest(__global const float4* texels, int4 img, int wrap, float2 st) {
    float s = wrap_coord(st.x, wrap), t = wrap_coord(st.y, wrap);
    int c = min((int)(s * (float)img.z), img.z - 1);
    int r = min((int)(t * (float)img.w), img.w - 1);
    return texel_at(texels, img, c, r);
}

// Bilinear interpolation between the four texels whose centres ((c + 1/2) / C, (r + 1/2) / R)
// surround (s, t); neighbours beyond an edge are wrapped by index, so repeating textures have no
// seam and clamped ones hold the edge texel.
float4 image_bilinear(__global const float4* texels, int4 img, int wrap, float2 st) {
    float x = reduce_coord(st.x, wrap) * (float)img.z - 0.5f;
    float y = reduce_coord(st.y, wrap) * (float)img.w - 0.5f;
    float x0 = floor(x), y0 = floor(y);
    float fx = x - x0, fy = y - y0;
    int c0 = (int)x0, r0 = (int)y0;
    int ca = wrap_index_near(c0, img.z, wrap), cb = wrap_index_near(c0 + 1, img.z, wrap);
    int ra = wrap_index_near(r0, img.w, wrap), rb = wrap_index_near(r0 + 1, img.w, wrap);
    float4 bottom = texel_at(texels, img, ca, ra) * (1.0f - fx) + texel_at(texels, img, cb, ra) * fx;
    float4 top = texel_at(texels, img, ca, rb) * (1.0f - fx) + texel_at(texels, img, cb, rb) * fx;
    return bottom * (1.0f - fy) + top * fy;
}

// ---------------------------------------------------------------------------- procedures
// Each is a function over the unit square (after wrapping), so it tiles like a bitmap.

// n x n squares alternating between two colours.
inline float checker(float s, float t, int n) {
    int i = (int)floor(s * (float)n), j = (int)floor(t * (float)n);
    return (float)((i + j) & 1);
}

// Slide 47, verbatim: 1 (white) at the centre falling to 0 at radius 0.3, 0.2 outside.
inline float fake_sphere(float s, float t) {
    float r = sqrt((s - 0.5f) * (s - 0.5f) + (t - 0.5f) * (t - 0.5f));
    if (r < 0.3f) return 1.0f - r / 0.3f;
    return 0.2f;
}

// 1 in the mortar, 0 on a brick: `rows` courses of `columns` bricks, every other course shifted
// by half a brick, mortar joints `mortar` wide (in units of the unit square).
inline float bricks(float s, float t, float rows, float columns, float mortar) {
    float y = t * rows;
    float course = floor(y);
    float fy = y - course;
    float x = s * columns + 0.5f * (float)((int)course & 1);
    float fx = x - floor(x);
    float mx = 0.5f * mortar * columns, my = 0.5f * mortar * rows;  // half a joint, in brick units
    return (fx < mx || fx > 1.0f - mx || fy < my || fy > 1.0f - my) ? 1.0f : 0.0f;
}

// Integer hash (lowbias32 after Chris Wellons) of a lattice point: uniform in [0, 1).
inline float lattice_value(int i, int j, int period, uint seed) {
    uint x = (uint)wrap_index(i, period, WRAP_REPEAT), y = (uint)wrap_index(j, period, WRAP_REPEAT);
    uint h = (x * 0x8da6b343u) ^ (y * 0xd8163841u) ^ (seed * 0xcb1ab31fu);
    h ^= h >> 16;
    h *= 0x7feb352du;
    h ^= h >> 15;
    h *= 0x846ca68bu;
    h ^= h >> 16;
    return (float)(h >> 8) * 0x1p-24f;
}

// Value noise on a lattice of spacing 1, periodic with `period` cells, smoothstep-interpolated.
float value_noise(float x, float y, int period, uint seed) {
    float x0 = floor(x), y0 = floor(y);
    int i = (int)x0, j = (int)y0;
    float u = x - x0, v = y - y0;
    u = u * u * (3.0f - 2.0f * u);
    v = v * v * (3.0f - 2.0f * v);
    float a = lattice_value(i, j, period, seed), b = lattice_value(i + 1, j, period, seed);
    float c = lattice_value(i, j + 1, period, seed), d = lattice_value(i + 1, j + 1, period, seed);
    float lo = a + (b - a) * u, hi = c + (d - c) * u;
    return lo + (hi - lo) * v;
}

// Fractal sum of `octaves` noise layers, `frequency` cells across the unit square at the first,
// each next one twice as fine and half as strong; normalised to [0, 1] and tileable.
float fbm(float s, float t, int frequency, int octaves, uint seed) {
    float sum = 0.0f, amp = 1.0f, norm = 0.0f;
    int f = frequency;
    for (int k = 0; k < octaves; ++k) {
        sum += amp * value_noise(s * (float)f, t * (float)f, f, seed + (uint)k);
        norm += amp;
        amp *= 0.5f;
        f *= 2;
    }
    return sum / norm;
}

// Marble: sine stripes along s, displaced by turbulence (Perlin's classic construction).
inline float marble(float s, float t, float stripes, float turbulence, int frequency, int octaves, uint seed) {
    float phase = s * stripes + turbulence * fbm(s, t, frequency, octaves, seed);
    return 0.5f + 0.5f * sinpi(2.0f * phase);
}

// ---------------------------------------------------------------------------- lookup

// texture(u, v) of reference i: the uv transform, then the image lookup or the procedure.
float3 texture_value(__global const Texture* textures, __global const float4* texels, int i, float2 uv) {
    __global const Texture* tx = &textures[i];
    float4 xf = tx->xform, off = tx->offset;
    float2 st = (float2)(xf.x * uv.x + xf.y * uv.y + off.x, xf.z * uv.x + xf.w * uv.y + off.y);
    int kind = tx->image.x, wrap = tx->mode.x;
    float3 value;
    if (kind == TEX_IMAGE) {
        float4 c = tx->mode.y == FILTER_NEAREST ? image_nearest(texels, tx->image, wrap, st)
                                                : image_bilinear(texels, tx->image, wrap, st);
        value = c.xyz;
    } else {
        float s = wrap_coord(st.x, wrap), t = wrap_coord(st.y, wrap);
        float v;
        if (kind == TEX_CHECKER) v = checker(s, t, tx->mode.z);
        else if (kind == TEX_FAKESPHERE) v = fake_sphere(s, t);
        else if (kind == TEX_BRICKS) v = bricks(s, t, off.z, off.w, tx->color0.w);
        else if (kind == TEX_NOISE) v = fbm(s, t, (int)off.z, tx->mode.z, (uint)tx->mode.w);
        else v = marble(s, t, off.z, off.w, (int)tx->color0.w, tx->mode.z, (uint)tx->mode.w);
        value = tx->color0.xyz + (tx->color1.xyz - tx->color0.xyz) * v;
    }
    return value * tx->factor.xyz;
}

// ---------------------------------------------------------------------------- (s, t) of shapes

// A sphere's own (s, t) from its outward unit normal: longitude s (0.5 facing +z, growing
// towards +x), latitude t (1 at the +y pole), so a lat-long image appears upright.
inline float2 sphere_uv(float3 n) {
    return (float2)(0.5f + 0.5f * atan2pi(n.x, n.z), 1.0f - acospi(clamp(n.y, -1.0f, 1.0f)));
}

// An orthonormal tangent frame (t, b) of unit normal n (Duff et al. 2017): for n = +y it is
// (+x, -z), for n = +z (+x, +y).
inline void tangent_frame(float3 n, float3* t, float3* b) {
    float sign = n.z >= 0.0f ? 1.0f : -1.0f;
    float a = -1.0f / (sign + n.z);
    float c = n.x * n.y * a;
    *t = (float3)(1.0f + sign * n.x * n.x * a, sign * c, -sign * n.x);
    *b = (float3)(c, sign + n.y * n.y * a, -n.y);
}

// A plane's own (s, t): world units along its tangent frame, from the point nearest the origin.
inline float2 plane_uv(float3 p, float3 n) {
    float3 t, b;
    tangent_frame(n, &t, &b);
    return (float2)(dot(p, t), dot(p, b));
}

// (s, t) by projection (UVMAP_*) of world point p with outward unit normal n.
float2 uv_project(__global const UvMap* m, float3 p, float3 n, float2 own) {
    int kind = m->info.x;
    if (kind == UVMAP_UV) return own;
    float3 q = (float3)(dot(m->q[0].xyz, p) + m->q[0].w, dot(m->q[1].xyz, p) + m->q[1].w,
                        dot(m->q[2].xyz, p) + m->q[2].w);
    if (kind == UVMAP_PLANAR) return q.xy;
    if (kind == UVMAP_BOX) {
        // The face the object-space normal points to most, each seen upright from outside.
        float3 no = (float3)(dot(m->normal[0].xyz, n), dot(m->normal[1].xyz, n), dot(m->normal[2].xyz, n));
        float3 a = fabs(no);
        if (a.x >= a.y && a.x >= a.z) return no.x > 0.0f ? (float2)(1.0f - q.z, q.y) : (float2)(q.z, q.y);
        if (a.y >= a.z) return no.y > 0.0f ? (float2)(q.x, 1.0f - q.z) : (float2)(q.x, q.z);
        return no.z > 0.0f ? (float2)(q.x, q.y) : (float2)(1.0f - q.x, q.y);
    }
    float3 d = q - 0.5f;
    float s = 0.5f + 0.5f * atan2pi(d.x, d.z);
    if (kind == UVMAP_CYLINDRICAL) return (float2)(s, q.y);
    float len = length(d);
    return (float2)(s, len > 0.0f ? 1.0f - acospi(clamp(d.y / len, -1.0f, 1.0f)) : 0.5f);
}
