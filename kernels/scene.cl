// The scene as the device sees it: buffers that exist only when the scene has that feature
// (HAS_TRIANGLES, HAS_SPHERES, HAS_PLANES, HAS_VERTEX_NORMALS). SCENE_PARAMS spells the kernel
// parameters and SCENE_ARGS rebuilds the Scene from them; clrender/device_scene.py passes the
// buffers in exactly this order.
// requires: types.cl numerics.cl maps.cl

#ifdef HAS_TRIANGLES
#define TRI_PARAMS , __global const float4* tri_pos, __global const int* tri_mat, __global const float4* leaf_pos
#define TRI_INIT s.tri_pos = tri_pos; s.tri_mat = tri_mat; s.leaf_pos = leaf_pos;
#else
#define TRI_PARAMS
#define TRI_INIT
#endif
#ifdef HAS_VERTEX_NORMALS
#define NRM_PARAMS , __global const float4* tri_nrm
#define NRM_INIT s.tri_nrm = tri_nrm;
#else
#define NRM_PARAMS
#define NRM_INIT
#endif
#ifdef HAS_ANISOTROPIC
#define TAN_PARAMS , __global const float4* tri_tangent
#define TAN_INIT s.tri_tangent = tri_tangent;
#else
#define TAN_PARAMS
#define TAN_INIT
#endif
#ifdef HAS_SPHERES
#define SPH_PARAMS , __global const float4* spheres, __global const int* sphere_mat
#define SPH_INIT s.spheres = spheres; s.sphere_mat = sphere_mat;
#else
#define SPH_PARAMS
#define SPH_INIT
#endif
#ifdef HAS_PLANES
#define PLN_PARAMS , __global const float4* planes, __global const int* plane_mat
#define PLN_INIT s.planes = planes; s.plane_mat = plane_mat;
#else
#define PLN_PARAMS
#define PLN_INIT
#endif

#ifdef HAS_AREA_LIGHTS
#define AREA_PARAMS , __global const int* light_tris, __global const float* light_cdf, \
                      __global const int* tri_light, __global const int* sphere_light
#define AREA_INIT s.light_tris = light_tris; s.light_cdf = light_cdf; s.tri_light = tri_light; s.sphere_light = sphere_light;
#else
#define AREA_PARAMS
#define AREA_INIT
#endif

#ifdef HAS_MOTION
#define MOTION_PARAMS , __global const float4* motions, __global const int* tri_motion, __global const int* sphere_motion
#define MOTION_INIT s.motions = motions; s.tri_motion = tri_motion; s.sphere_motion = sphere_motion;
#else
#define MOTION_PARAMS
#define MOTION_INIT
#endif

// With transmitting materials (whatever a method's HAS_REFRACTION says, so that the buffers
// depend on the scene alone):
#ifdef HAS_COINCIDENT_FLAGS
#define GLASS_PARAMS , __global const int* tri_coincident, __global const float4* sphere_contact
#define GLASS_INIT s.tri_coincident = tri_coincident; s.sphere_contact = sphere_contact;
#else
#define GLASS_PARAMS
#define GLASS_INIT
#endif

#define SCENE_PARAMS                                                                       \
    __global const float4* bvh_nodes, __global const int* prim_refs,                      \
    __global const Material* materials, __global const Light* lights,                     \
    int num_lights, int num_planes                                                         \
    TRI_PARAMS NRM_PARAMS TAN_PARAMS SPH_PARAMS PLN_PARAMS AREA_PARAMS MOTION_PARAMS GLASS_PARAMS MAPS_PARAMS

#define SCENE_INIT(s)                                                                      \
    Scene s;                                                                               \
    s.bvh_nodes = bvh_nodes; s.prim_refs = prim_refs;                                      \
    s.materials = materials; s.lights = lights;                                            \
    s.num_lights = num_lights; s.num_planes = num_planes;                                  \
    TRI_INIT NRM_INIT TAN_INIT SPH_INIT PLN_INIT AREA_INIT MOTION_INIT GLASS_INIT MAPS_INIT(s)

typedef struct {
    __global const float4* bvh_nodes;  // BVH_WIDTH-wide records, see pack_bvh() in clrender/device_scene.py
    __global const int* prim_refs;
    __global const Material* materials;
    __global const Light* lights;
    int num_lights;
    int num_planes;
#ifdef HAS_TRIANGLES
    __global const float4* tri_pos;  // 3 vertices per triangle, w unused (aligned loads)
    __global const int* tri_mat;
    // The corners again, in BVH leaf order: prim_refs slot k's triangle at 3k (a sphere's slot
    // holds triangle 0's, unused), so a leaf's triangles are one contiguous read for the
    // traversal (device_scene.py leaf_positions).
    __global const float4* leaf_pos;
#endif
#ifdef HAS_VERTEX_NORMALS
    // 3 per triangle, one normal per corner; w of the first is 1 where the triangle has them,
    // else all are zero (a mesh without normals beside one with them: the geometric normal).
    __global const float4* tri_nrm;
#endif
#ifdef HAS_ANISOTROPIC
    __global const float4* tri_tangent;  // dp/du per triangle (clrender/device_scene.py)
#endif
#ifdef HAS_SPHERES
    __global const float4* spheres;  // centre, radius
    __global const int* sphere_mat;
#endif
#ifdef HAS_PLANES
    __global const float4* planes;  // per plane: unit normal n, offset w (dot(n, x) = w), then its
                                    // bound: centre, radius^2 (+inf: none; device_scene.py plane_rows)
    __global const int* plane_mat;
#endif
#ifdef HAS_AREA_LIGHTS
    __global const int* light_tris;    // emissive triangles grouped per area light
    __global const float* light_cdf;   // cumulative area fraction within each light
    __global const int* tri_light;     // area light of each triangle or -1 (buffer of 1 if none)
    __global const int* sphere_light;  // area light of each sphere or -1
#endif
#ifdef HAS_MOTION
    __global const float4* motions;   // 3 per motion: (pivot, angle), (axis, 0), (translate, 0)
    __global const int* tri_motion;   // motion of each triangle or -1
    __global const int* sphere_motion;
#endif
#ifdef HAS_COINCIDENT_FLAGS
    __global const int* tri_coincident;    // 1: a transmitting triangle near an opaque surface
    __global const float4* sphere_contact;  // lo, hi: where a sphere's hit may meet an opaque one
                                            // (both: device_scene.py coincident_candidates)
#endif
#ifdef HAS_MAPS
    SceneMaps maps;  // textures, environment and shadow maps (kernels/maps.cl)
#endif
} Scene;

#ifdef HAS_MOTION
// Where rigid motion `id` carries point p at time t (see clrender/scene.py Motion).
float3 motion_apply(const Scene* s, int id, float3 p, float t) {
    float4 pivot_angle = s->motions[3 * id];
    float3 axis = s->motions[3 * id + 1].xyz;
    float3 v = p - pivot_angle.xyz;
    float a = pivot_angle.w * t;
    float c = cos(a), sn = sin(a);
    float3 r = v * c + cross(axis, v) * sn + axis * (dot(axis, v) * (1.0f - c));  // Rodrigues
    return pivot_angle.xyz + r + t * s->motions[3 * id + 2].xyz;
}
#endif

#ifdef HAS_SPHERES
// Sphere i (centre, radius) at time t.
inline float4 sphere_at(const Scene* s, int i, float t) {
    float4 sp = s->spheres[i];
#ifdef HAS_MOTION
    int id = s->sphere_motion[i];
    if (id >= 0) sp.xyz = motion_apply(s, id, sp.xyz, t);
#endif
    return sp;
}
#endif

#ifdef HAS_TRIANGLES
// Corners of triangle i at time t.
inline void triangle_vertices(const Scene* s, int i, float t, float3* p0, float3* p1, float3* p2) {
    *p0 = s->tri_pos[3 * i + 0].xyz;
    *p1 = s->tri_pos[3 * i + 1].xyz;
    *p2 = s->tri_pos[3 * i + 2].xyz;
#ifdef HAS_MOTION
    int id = s->tri_motion[i];
    if (id >= 0) {
        *p0 = motion_apply(s, id, *p0, t);
        *p1 = motion_apply(s, id, *p1, t);
        *p2 = motion_apply(s, id, *p2, t);
    }
#endif
}
#endif

// Faces both normals towards the side the ray came from and records which side that was.
inline void orient_normals(SurfaceHit* sh, float3 d) {
    sh->front = dot(d, sh->ng) < 0.0f;
    if (!sh->front) {
        sh->ng = -sh->ng;
        sh->ns = -sh->ns;
    }
    if (dot(sh->ns, sh->ng) < 0.0f) sh->ns = sh->ng;  // an interpolated normal facing away
}

// Where a hit lies, all a ray spawned there needs: the point from the surface's own
// parameterisation, a conservative bound of its rounding error (pbrt-v4's bounds), the unit
// geometric normal as the surface is wound (not yet facing the ray) and the material.
// surface_at adds what shading needs; prefer_coincident_opaque (bvh.cl) needs only this.
void surface_point(const Scene* s, const Ray* r, const Hit* h, SurfaceHit* sh) {
    sh->time = r->time;
#ifdef HAS_TRIANGLES
    if (h->kind == PRIM_TRIANGLE) {
        float3 p0, p1, p2;
        triangle_vertices(s, h->index, r->time, &p0, &p1, &p2);
        float b0 = 1.0f - h->b1 - h->b2;
        sh->p = b0 * p0 + h->b1 * p1 + h->b2 * p2;
        // Isotropic: the intersection tests mix every coordinate (translation, shear), so a point
        // exactly on an axis-aligned plane (p.y == 0) still needs an offset of its magnitude.
        sh->perr = (float3)(gamma_n(7) * max3(fabs(b0 * p0) + fabs(h->b1 * p1) + fabs(h->b2 * p2)));
        sh->ng = normalize(cross(p1 - p0, p2 - p0));
        sh->material = s->tri_mat[h->index];
    }
#endif
#ifdef HAS_SPHERES
    if (h->kind == PRIM_SPHERE) {
        float4 sp = sphere_at(s, h->index, r->time);
        // Two ways to the point: re-projected onto the sphere (error ~ eps (|c| + r), best for
        // small spheres far away) or o + t d (error ~ eps (|o| + t|d|), best for huge spheres
        // seen from near their surface). Keep whichever bound is tighter.
        float3 v = r->o + h->t * r->d - sp.xyz;
        sh->p = sp.xyz + v * (sp.w / length(v));
        sh->perr = gamma_n(6) * (fabs(sp.xyz) + fabs(sh->p - sp.xyz));
#ifdef cl_khr_fp64
        // t is accurate to a few roundings here (see sphere_roots); without doubles it is not.
        float3 td = h->t * r->d;
        float3 err_ray = gamma_n(10) * (fabs(r->o) + fabs(td));
        if (err_ray.x + err_ray.y + err_ray.z < sh->perr.x + sh->perr.y + sh->perr.z) {
            sh->p = r->o + td;
            sh->perr = err_ray;
        }
#endif
        sh->ng = (sh->p - sp.xyz) / sp.w;
        sh->ng = normalize(sh->ng);
        sh->material = s->sphere_mat[h->index];
    }
#endif
#ifdef HAS_PLANES
    if (h->kind == PRIM_PLANE) {
        float4 pl = s->planes[2 * h->index];
        float3 p = r->o + h->t * r->d;
        sh->p = p - (dot(pl.xyz, p) - pl.w) * pl.xyz;  // project onto the plane
        // Isotropic, as for triangles: the plane test's dot(n, o) mixes every coordinate, so a
        // point on y = 0 of a plane whose normal is (0, 1, 6e-17) (Mitsuba's rotated disk)
        // needs an offset of its x and z magnitudes; by its own |p.y| = 0 it got none and 15 %
        // of its shadow rays were blocked by the plane itself.
        sh->perr = (float3)(gamma_n(6) * (max3(fabs(sh->p)) + fabs(pl.w)));
        sh->ng = pl.xyz;
        sh->material = s->plane_mat[h->index];
    }
#endif
}

// Builds the shading record of a hit: surface_point's point, error bound, normal and material,
// plus the shading normal, surface coordinates and textured coefficients, both normals facing
// the side the ray came from.
SurfaceHit surface_at(const Scene* s, const Ray* r, const Hit* h) {
    SurfaceHit sh;
    surface_point(s, r, h, &sh);
    sh.ns = sh.ng;
    sh.uv = (float2)(0.0f);
#ifdef HAS_TRIANGLES
    if (h->kind == PRIM_TRIANGLE) {
#ifdef HAS_VERTEX_NORMALS
        __global const float4* corner_n = s->tri_nrm + 3 * h->index;
        if (corner_n[0].w != 0.0f) {
            float b0 = 1.0f - h->b1 - h->b2;
            float3 n = b0 * corner_n[0].xyz + h->b1 * corner_n[1].xyz + h->b2 * corner_n[2].xyz;
            float len = length(n);
            if (len > 0.0f) {
                n /= len;
                sh.ns = dot(n, sh.ng) < 0.0f ? -n : n;  // keep the geometric winding's side
            }
        }
#endif
        sh.uv = (float2)(h->b1, h->b2);
    }
#endif
    // A sphere's (and a plane's) uv is texture_surface's to compute, where a texture reads it: its
    // atan2pi and acospi cost 2 % of a path tracer's time on a scene of spheres.
#ifdef HAS_ANISOTROPIC
    // Mitsuba's tangents: a triangle's dp/du; a sphere's along its azimuth about z, (-y, x, 0)
    sh.dpdu = (float3)(-sh.ng.y, sh.ng.x, 0.0f);
#ifdef HAS_TRIANGLES
    if (h->kind == PRIM_TRIANGLE) sh.dpdu = s->tri_tangent[h->index].xyz;
#endif
#endif
#ifdef HAS_TEXTURES
    texture_surface(&s->maps, &s->materials[sh.material], h, &sh);
#endif
    orient_normals(&sh, r->d);
    return sh;
}
