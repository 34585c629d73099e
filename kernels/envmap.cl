// Environment maps (slides 37-38): the radiance arriving from every direction, as seen from the
// scene's centre and assumed infinitely far away. Cube maps hold six views (one per face of a
// cube), sphere maps one image: a mirror ball (what an orthographic camera sees in a mirrored
// sphere) or a latitude-longitude panorama. The scanline renderer uses them as reflection and
// refraction maps, the ray and path tracers as the background of rays that leave the scene.
//
// Directions are turned into the map's frame (rot) first. Conventions (docs/scene-format.md):
// - cube face k in +x, -x, +y, -y, +z, -z order is the image clrender's camera renders from the
//   centre looking along that axis with a 90 degree field of view, up +y for the side faces, up -z
//   looking up (+y) and up +z looking down (-y);
// - mirror ball: the ball seen from +z, image up = +y;
// - lat-long: the centre column looks along +z, columns run towards -x (to the right, seen from
//   inside), the top row is +y (half a row below it, or on it with info.z as Mitsuba has it).
// requires: types.cl texture.cl

#define ENV_CUBE 0
#define ENV_MIRROR_BALL 1
#define ENV_LATLONG 2

typedef struct {
    int4 info;     // x: ENV_*, y: FILTER_*, z: lat-long rows on the poles (Mitsuba's)
    int4 face[6];  // per face (sphere maps: face[0]): (TEX_IMAGE, first texel, C, R)
    float4 rot[3]; // rows: world direction -> map frame
    float4 scale;  // rgb radiance multiplier
} Environment;

// Forward, up and right (= forward x up, the camera's right) of cube face k.
inline void cube_face_frame(int k, float3* f, float3* u, float3* r) {
    int axis = k >> 1;
    float sign = (k & 1) ? -1.0f : 1.0f;
    *f = axis == 0 ? (float3)(sign, 0.0f, 0.0f) : (axis == 1 ? (float3)(0.0f, sign, 0.0f) : (float3)(0.0f, 0.0f, sign));
    *u = axis == 1 ? (float3)(0.0f, 0.0f, -sign) : (float3)(0.0f, 1.0f, 0.0f);
    *r = cross(*f, *u);
}

// Cube face and its (s, t) (t from the bottom row) for direction d.
inline int cube_face_st(float3 d, float2* st) {
    float3 a = fabs(d);
    int k = a.x >= a.y && a.x >= a.z ? (d.x >= 0.0f ? 0 : 1) : (a.y >= a.z ? (d.y >= 0.0f ? 2 : 3) : (d.z >= 0.0f ? 4 : 5));
    float3 f, u, r;
    cube_face_frame(k, &f, &u, &r);
    float ma = dot(d, f);
    *st = (float2)(0.5f * (dot(d, r) / ma + 1.0f), 0.5f * (dot(d, u) / ma + 1.0f));
    return k;
}

// World direction d (any length) as a unit direction in the map's frame.
inline float3 environment_frame(__global const Environment* env, float3 d) {
    return normalize((float3)(dot(env->rot[0].xyz, d), dot(env->rot[1].xyz, d), dot(env->rot[2].xyz, d)));
}

// The lat-long (s, t) of map-frame unit direction m: s = (1 - phi / pi) / 2, t = 1 - theta / pi
// (builtins.cl's atan2pi_poly and acospi_poly: kernels/path.cl's lanes take the same bits).
inline float2 latlong_st(float3 m) {
    return (float2)(0.5f - 0.5f * atan2pi_poly(m.x, m.z), 1.0f - acospi_poly(clamp(m.y, -1.0f, 1.0f)));
}

// The radiance the map holds at (s, t): its filtered texel times the scale.
inline float3 environment_texel(__global const Environment* env, __global const float4* texels, int4 img, int wrap,
                                float2 st) {
    float4 c = env->info.y == FILTER_NEAREST ? image_nearest(texels, img, wrap, st) : image_bilinear(texels, img, wrap, st);
    return c.xyz * env->scale.xyz;
}

// A lat-long map's radiance at (s, t) (latlong_st's coordinates).
inline float3 latlong_radiance(__global const Environment* env, __global const float4* texels, float2 st) {
    int4 img = env->face[0];
    if (env->info.z) {  // rows on the poles: row i from the top at latitude pi i / (R - 1)
        float rows = (float)img.w;
        st.y = (st.y * (rows - 1.0f) + 0.5f) / rows;
    }
    return environment_texel(env, texels, img, WRAP_REPEAT, st);  // longitude wraps around
}

// Radiance arriving along direction -d, i.e. seen looking along d (any length).
float3 environment_lookup(__global const Environment* env, __global const float4* texels, float3 d) {
    d = environment_frame(env, d);
    int kind = env->info.x;
    if (kind == ENV_LATLONG) return latlong_radiance(env, texels, latlong_st(d));
    float2 st;
    int4 img = env->face[0];
    if (kind == ENV_CUBE) {
        img = env->face[cube_face_st(d, &st)];
    } else {  // ENV_MIRROR_BALL
        float m = 2.0f * sqrt(d.x * d.x + d.y * d.y + (d.z + 1.0f) * (d.z + 1.0f));
        st = m > 0.0f ? (float2)(d.x / m + 0.5f, d.y / m + 0.5f) : (float2)(0.5f, 0.0f);
    }
    return environment_texel(env, texels, img, WRAP_CLAMP, st);
}
