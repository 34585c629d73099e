// Ray packets for CPU devices: one work-item traces RAY_PACKET rays (8 or 16) together, one
// ray per lane of float8/float16 vectors, through the same BVH as bvh.cl, with one
// shared stack and a mask of the rays still in play. PoCL does not vectorise across
// work-items when the kernel has loops (traversal is one), so a single ray per work-item runs
// as scalar code; a packet puts the vector units to work whenever its rays visit the same
// nodes and triangles (camera rays, shadow rays to one light). GPUs should keep bvh.cl's one
// ray per work-item. Selected with -DRAY_PACKET=16 (or 8); used by trace_rays.cl.
//
// Per lane, every test is the scalar one (same operations, same order: slab_test_x<W> and
// intersect_triangle_x<W> are the instances of one source), so a packet finds the hits that
// intersect_scene finds; only which of several primitives at exactly the same distance wins
// may differ, since the visiting order differs.
// Spheres in the leaves are tested against the whole packet too, planes before the tree lane
// by lane (lanes_closest); scenes with moving shapes trace each ray alone (bvh.cl).
// requires: types.cl numerics.cl intersect.cl scene.cl bvh.cl lanes.cl film.cl

#ifdef RAY_PACKET
#if RAY_PACKET != 8 && RAY_PACKET != 16
#error "RAY_PACKET must be 8 or 16"
#endif

#define PCAT_(a, b) a##b
#define PCAT(a, b) PCAT_(a, b)
#define floatP PCAT(float, RAY_PACKET)
#define intP PCAT(int, RAY_PACKET)
#define vec3xP PCAT(vec3x, RAY_PACKET)
#define ANY_P PCAT(ANY_, RAY_PACKET)
#define slab_test_xP PCAT(slab_test_x, RAY_PACKET)
#define intersect_triangle_xP PCAT(intersect_triangle_x, RAY_PACKET)
#define intersect_sphere_xP PCAT(intersect_sphere_x, RAY_PACKET)
#define ABS_P(x) PCAT(as_float, RAY_PACKET)(PCAT(as_int, RAY_PACKET)(x) & 0x7fffffff)

#if RAY_PACKET == 16
#define LANE_BITS (int16)(1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096, 8192, 16384, 32768)
#define LANE_IDS (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15)
// Horizontal reductions by halves (swizzles, no builtin calls).
inline float hmin_p(float16 v) {
    float8 a = v.lo < v.hi ? v.lo : v.hi;
    float4 b = a.lo < a.hi ? a.lo : a.hi;
    float2 c = b.lo < b.hi ? b.lo : b.hi;
    return c.x < c.y ? c.x : c.y;
}
inline float hmax_p(float16 v) {
    float8 a = v.lo > v.hi ? v.lo : v.hi;
    float4 b = a.lo > a.hi ? a.lo : a.hi;
    float2 c = b.lo > b.hi ? b.lo : b.hi;
    return c.x > c.y ? c.x : c.y;
}
inline int hor_p(int16 v) {
    int8 a = v.lo | v.hi;
    int4 b = a.lo | a.hi;
    int2 c = b.lo | b.hi;
    return c.x | c.y;
}
#else
#define LANE_BITS (int8)(1, 2, 4, 8, 16, 32, 64, 128)
#define LANE_IDS (int8)(0, 1, 2, 3, 4, 5, 6, 7)
inline float hmin_p(float8 v) {
    float4 b = v.lo < v.hi ? v.lo : v.hi;
    float2 c = b.lo < b.hi ? b.lo : b.hi;
    return c.x < c.y ? c.x : c.y;
}
inline float hmax_p(float8 v) {
    float4 b = v.lo > v.hi ? v.lo : v.hi;
    float2 c = b.lo > b.hi ? b.lo : b.hi;
    return c.x > c.y ? c.x : c.y;
}
inline int hor_p(int8 v) {
    int4 b = v.lo | v.hi;
    int2 c = b.lo | b.hi;
    return c.x | c.y;
}
#endif

// Lane masks (-1/0 per lane) <-> bit masks (bit j = lane j), for the stack.
inline int lane_bits(intP m) { return PCAT(MASK_BITS_, RAY_PACKET)(m); }
inline intP lane_mask(int bits) { return ((intP)(bits) & LANE_BITS) != 0; }

// Component k (per lane: 0, 1, 2) of v.
inline floatP pick_axis(vec3xP v, intP k) { return k == 0 ? v.x : (k == 1 ? v.y : v.z); }

// One corner, broadcast and permuted per lane for each ray's shear.
inline vec3xP permute_corner(float4 p, intP kx, intP ky, intP kz) {
    vec3xP v = {(floatP)(p.x), (floatP)(p.y), (floatP)(p.z)};
    vec3xP q = {pick_axis(v, kx), pick_axis(v, ky), pick_axis(v, kz)};
    return q;
}

typedef struct {
    vec3xP o, d;   // origins and directions
    floatP tmax;   // segments (0, tmax]; closest mode shortens them
} RayPacket;

#ifdef HAS_SPHERES
// Sphere i against the rays in the lanes of m, all at once (intersect.cl's sphere test at the
// packet's width: per lane the scalar test's bits). Closest mode: the sphere replaces a lane's
// hit by bvh.cl's nearer_hit rule (*prim: >= 0 a triangle, -1 nothing yet or a plane, <= -2
// the sphere -2 - prim; a triangle wins a tie, a plane loses it, a lower sphere wins it).
// Visible mode: a hit lane is done.
inline void packet_sphere(const Scene* s, RayPacket* r, intP m, int i, const int mode, intP* prim, intP* alive) {
    if (mode == TRACE_OPAQUE && material_transmits(s, s->sphere_mat[i])) return;
    float4 sp = s->spheres[i];
    vec3xP c = {(floatP)(sp.x), (floatP)(sp.y), (floatP)(sp.z)};
    floatP t;
    intP h = intersect_sphere_xP(r->o, r->d, r->tmax, c, (floatP)(sp.w), m, &t);
    if (mode == TRACE_VISIBLE) {
        *prim = h ? (intP)(-2 - i) : *prim;
        *alive = *alive & !h;
        return;
    }
    intP tie_won = (*prim == -1) | ((*prim <= -2) & ((intP)(i) < -2 - *prim));
    h = h & ((t < r->tmax) | ((t == r->tmax) & tie_won));
    r->tmax = h ? t : r->tmax;
    *prim = h ? (intP)(-2 - i) : *prim;
}
#endif

// Closest hit (mode TRACE_CLOSEST, or TRACE_OPAQUE among opaque primitives alone: per lane *b1,
// *b2 and *prim, the triangle hit or -1, with r->tmax its distance), transmittance (TRACE_TRANSMIT: *tr, zero once blocked) or visibility
// (TRACE_VISIBLE: *prim a triangle on the segment, -1 if none) of the rays in the lanes of
// `alive`. Triangles and (closest and visible modes) spheres; planes and motion are the
// caller's (lanes_closest, lanes_visible).
inline __attribute__((always_inline)) void trace_packet_body(const Scene* s, RayPacket* r, intP alive,
                                                             const int mode, floatP* b1, floatP* b2, intP* prim,
                                                             vec3xP* tr) {
    // The shear of each lane's ray, exactly as ray_shear computes it.
    vec3xP ad = {ABS_P(r->d.x), ABS_P(r->d.y), ABS_P(r->d.z)};
    intP kz = ad.x > ad.y ? (ad.x > ad.z ? (intP)(0) : (intP)(2)) : (ad.y > ad.z ? (intP)(1) : (intP)(2));
    intP kx = kz == 2 ? (intP)(0) : kz + 1;
    intP ky = kx == 2 ? (intP)(0) : kx + 1;
    floatP dz = pick_axis(r->d, kz);
    intP flip = dz < 0.0f;  // keep the winding
    intP tmp = kx;
    kx = flip ? ky : kx;
    ky = flip ? tmp : ky;
    vec3xP shear = {pick_axis(r->d, kx) / dz, pick_axis(r->d, ky) / dz, 1.0f / dz};
    vec3xP op = {pick_axis(r->o, kx), pick_axis(r->o, ky), pick_axis(r->o, kz)};
    vec3xP inv_d = {1.0f / r->d.x, 1.0f / r->d.y, 1.0f / r->d.z};
    bool parallel = ANY_P((ABS_P(inv_d.x) == INFINITY) | (ABS_P(inv_d.y) == INFINITY) |
                          (ABS_P(inv_d.z) == INFINITY));
    intP neg_x = inv_d.x < 0.0f, neg_y = inv_d.y < 0.0f, neg_z = inv_d.z < 0.0f;
    const float slack = 1.0f + 2.0f * gamma_n(3);

    // Stack entries as in bvh.cl, plus the bit mask of the rays that entered the box; the
    // entry distance is the smallest over those rays.
    int stack_code[BVH_STACK], stack_bits[BVH_STACK];
    float stack_t[BVH_STACK];
    int top = 0;
    int code = 0, bits = lane_bits(alive);
    for (;;) {
        intP m = lane_mask(bits) & alive;
#ifdef PACKET_SINGLE_RAY
        if ((TRACE_KEEPS_NEAREST(mode) || mode == TRACE_VISIBLE) && bits != 0 && (bits & (bits - 1)) == 0) {
            // One ray left in this subtree (a big scene, PACKET_SINGLE_RAY: device_scene.py):
            // bvh.cl's walk, whose node and leaf tests take all of a node's children (or four
            // triangles) at once where the packet would take them one by one for a single lane.
            // Its hits obey the same rule (nearer_hit), so they are the packet's. (Walking two or
            // three rays so, one after the other, was 4 % slower on a 100k-triangle mesh with
            // 4-wide nodes, 0-3 % with 8-wide ones; shadow rays walked so made a 100k-triangle
            // diffuse mesh in the Cornell box 0.94 of the time.)
            int j = 31 - clz(bits);
            Ray ray = {(float3)(((float*)&r->o.x)[j], ((float*)&r->o.y)[j], ((float*)&r->o.z)[j]),
                       (float3)(((float*)&r->d.x)[j], ((float*)&r->d.y)[j], ((float*)&r->d.z)[j]),
                       ((float*)&r->tmax)[j], 0.0f};
            float3 unused = (float3)(1.0f);
            if (mode == TRACE_VISIBLE) {  // the walk to the first blocker
                Hit none;
                none.kind = PRIM_NONE;
                if (!walk_tree(s, &ray, TRACE_VISIBLE, &none, &unused, code)) {
                    ((int*)prim)[j] = 0;  // some blocker
                    ((int*)&alive)[j] = 0;
                    if (!ANY_P(alive)) return;
                }
                goto pop;
            }
            int p = ((int*)prim)[j];  // -1: nothing yet or a plane, which a triangle or sphere beats on a tie
            Hit best = {ray.tmax, ((float*)b1)[j], ((float*)b2)[j],
                        p >= 0 ? PRIM_TRIANGLE : (p <= -2 ? PRIM_SPHERE : PRIM_NONE), p >= 0 ? p : -2 - p};
            walk_tree(s, &ray, mode, &best, &unused, code);
            ((float*)&r->tmax)[j] = ray.tmax;
            ((float*)b1)[j] = best.b1;
            ((float*)b2)[j] = best.b2;
            ((int*)prim)[j] = best.kind == PRIM_TRIANGLE ? best.index : -2 - best.index;  // p again if no hit
            goto pop;
        }
#endif
        if (code >= 0) {
            __global const float* nf = (__global const float*)(s->bvh_nodes + BVH_NODE_SIZE * code);
            int key_of[BVH_WIDTH], child_bits[BVH_WIDTH];
            int nhit = 0;
#if BVH_WIDTH == 8
            // Slots fill from the first (pack_bvh), so the children end at the first empty one:
            // the packet skips the rest (8-wide records are often part full; mesh_glass 0.98).
            int used = BVH_WIDTH - COUNT_N(as_intN(((__global const floatN*)nf)[7]) < 0);
#endif
#pragma unroll
            for (int c = 0; c < BVH_WIDTH; ++c) {
#if BVH_WIDTH == 8
                if (c >= used) {
                    key_of[c] = INT_MAX;
                    child_bits[c] = 0;
                    continue;
                }
#endif
                // Child c's box (lane c of rows 0-5) against every ray; near plane per ray.
                float lx = nf[c], hx = nf[BVH_WIDTH + c], ly = nf[2 * BVH_WIDTH + c], hy = nf[3 * BVH_WIDTH + c];
                float lz = nf[4 * BVH_WIDTH + c], hz = nf[5 * BVH_WIDTH + c];
                vec3xP near = {neg_x ? (floatP)(hx) : (floatP)(lx), neg_y ? (floatP)(hy) : (floatP)(ly),
                               neg_z ? (floatP)(hz) : (floatP)(lz)};
                vec3xP far = {neg_x ? (floatP)(lx) : (floatP)(hx), neg_y ? (floatP)(ly) : (floatP)(hy),
                              neg_z ? (floatP)(lz) : (floatP)(hz)};
                floatP tn;
                intP h = slab_test_xP(near, far, r->o, inv_d, r->tmax, parallel, &tn) & m;
                child_bits[c] = lane_bits(h);
                // Sort key as in bvh.cl, from the nearest entry over the rays: distance bits
                // (>= +0) with the child in the low bits; boxes no ray entered sort last.
                // Only closest hits in big scenes (PACKET_SINGLE_RAY) take the order: other modes,
                // and scenes of fewer primitives, take the children as they come (ordered, the
                // Cornell box took 1.06x the time, Mitsuba's matpreview 0.94x; AVX-512 Zen 5).
#ifdef PACKET_SINGLE_RAY
                float t = TRACE_KEEPS_NEAREST(mode) ? hmin_p(h ? tn : (floatP)(INFINITY)) : 0.0f;
#else
                float t = 0.0f;
#endif
                key_of[c] = child_bits[c] ? (as_int(t) & ~(BVH_WIDTH - 1)) | c : INT_MAX;
                nhit += child_bits[c] != 0;
            }
            if (nhit > 0) {
                LanesN childs = {node_children(s, code)};
                LanesN keys = {sortN(VECTOR_N(key_of))};
                // Nearest child next, the others onto the stack, farthest first.
                for (int j = nhit - 1; j > 0; --j) {
                    int e = LANE_N(keys, j);
                    stack_code[top] = LANE_N(childs, e & (BVH_WIDTH - 1));
                    stack_bits[top] = child_bits[e & (BVH_WIDTH - 1)];
                    stack_t[top] = as_float(e & ~(BVH_WIDTH - 1));
                    ++top;
                }
                code = LANE_N(childs, keys.lane[0] & (BVH_WIDTH - 1));
                bits = child_bits[keys.lane[0] & (BVH_WIDTH - 1)];
                continue;
            }
        } else {
            int first, count;
            leaf_range(s, code, &first, &count);
            for (int k = first; k < first + count; ++k) {
                int ref = s->prim_refs[k];
#ifdef HAS_SPHERES
                if (ref < 0) {
                    if (mode != TRACE_TRANSMIT) packet_sphere(s, r, m, ~ref, mode, prim, &alive);
                    if (!ANY_P(alive)) return;
                    m = m & alive;
                    continue;
                }
#endif
#ifdef HAS_TRIANGLES
                if (mode == TRACE_OPAQUE && material_transmits(s, s->tri_mat[ref])) continue;
                __global const float4* v = s->leaf_pos + 3 * k;  // slot k's corners (kernels/scene.cl)
                vec3xP q0 = permute_corner(v[0], kx, ky, kz);
                vec3xP q1 = permute_corner(v[1], kx, ky, kz);
                vec3xP q2 = permute_corner(v[2], kx, ky, kz);
                floatP t, tb1, tb2;
                floatP reach = TRACE_KEEPS_NEAREST(mode) ? r->tmax * TIE_SLACK : r->tmax;  // ties: bvh.cl
                intP h = intersect_triangle_xP(op, shear, reach, q0, q1, q2, m, &t, &tb1, &tb2);
                if (!TRACE_KEEPS_NEAREST(mode) && !ANY_P(h)) continue;  // closest: the selects below cost less than the branch
                if (mode == TRACE_TRANSMIT) {
                    float3 kt = s->materials[s->tri_mat[ref]].kt.xyz;
                    tr->x = h ? tr->x * kt.x : tr->x;
                    tr->y = h ? tr->y * kt.y : tr->y;
                    tr->z = h ? tr->z * kt.z : tr->z;
                    // Rays with nothing left to transmit are done.
                    alive = alive & !(h & (tr->x <= 0.0f) & (tr->y <= 0.0f) & (tr->z <= 0.0f));
                    if (!ANY_P(alive)) return;
                    m = m & alive;
                } else if (mode == TRACE_VISIBLE) {
                    // Any surface blocks: the lane is done, *prim names a blocker.
                    *prim = h ? (intP)(ref) : *prim;
                    alive = alive & !h;
                    if (!ANY_P(alive)) return;
                    m = m & alive;
                } else {
                    // bvh.cl's nearer_triangle in every lane (prim < 0: no triangle yet).
                    h = h & ((t < r->tmax) | ((t == r->tmax) & ((*prim < 0) | ((intP)(ref) < *prim))));
                    r->tmax = h ? t : r->tmax;
                    *b1 = h ? tb1 : *b1;
                    *b2 = h ? tb2 : *b2;
                    *prim = h ? (intP)(ref) : *prim;
                }
#endif
            }
        }
#ifdef PACKET_SINGLE_RAY
    pop:
#endif
        for (;;) {
            if (top == 0) return;
            --top;
            bits = stack_bits[top] & lane_bits(alive);
            if (!bits) continue;
#ifndef PACKET_SINGLE_RAY
            break;  // (entries carry no distance: see the sort key)
#endif
            if (!TRACE_KEEPS_NEAREST(mode)) break;
            // Skip a box that every ray which entered it has passed: the nearest entry beyond
            // the farthest of their hits (with the rounding slack of bvh.cl).
            float reach = hmax_p(lane_mask(bits) ? r->tmax : (floatP)(-INFINITY));
            if (stack_t[top] <= reach * slack) break;
        }
        code = stack_code[top];
    }
}

// The packet of rays first .. first + RAY_PACKET - 1 of the buffers (lanes past count unused).
inline RayPacket load_packet(__global const float4* origins, __global const float4* dirs, int first, int count,
                             bool with_tmax, intP* alive) {
    RayPacket r;
    float* ox = (float*)&r.o.x;
    float* oy = (float*)&r.o.y;
    float* oz = (float*)&r.o.z;
    float* dx = (float*)&r.d.x;
    float* dy = (float*)&r.d.y;
    float* dz = (float*)&r.d.z;
    float* tm = (float*)&r.tmax;
    for (int j = 0; j < RAY_PACKET; ++j) {
        int i = first + j < count ? first + j : count - 1;  // repeat the last ray, unused
        float4 o = origins[i], d = dirs[i];
        ox[j] = o.x;
        oy[j] = o.y;
        oz[j] = o.z;
        dx[j] = d.x;
        dy[j] = d.y;
        dz[j] = d.z;
        tm[j] = with_tmax ? d.w : INFINITY;
    }
    *alive = first + LANE_IDS < count;
    return r;
}

#endif  // RAY_PACKET

#ifdef LANES
// Ray queries for the LANES rays of a lane-wide path tracer (kernels/path.cl): the closest hit
// of each lane's ray, as intersect_scene finds it, and the visibility of each lane's shadow
// segment, as unoccluded finds it. One lane, or moving shapes: bvh.cl ray by ray; otherwise
// planes lane by lane, then one packet traversal, then (with glass) bvh.cl's
// prefer_coincident_opaque for the lanes that hit a transmitting surface.
#if LANES == 1 || defined(HAS_MOTION)
#define LANES_BY_RAY
#elif !defined(RAY_PACKET) || RAY_PACKET != LANES
#error "LANES > 1 needs -DRAY_PACKET=LANES"
#endif

// Lane j's ray, of unbounded length.
inline Ray lane_ray(v3 o, v3 d, floatL time, int j) {
    Ray r = {v3_lane(o, j), v3_lane(d, j), INFINITY, lane_f(time, j)};
    return r;
}

// Writes hit h into lane j of lanes_closest's outputs.
inline void set_lane_hit(floatL* t, floatL* b1, floatL* b2, intL* kind, intL* index, int j, const Hit* h) {
    set_lane_f(t, j, h->t);
    set_lane_f(b1, j, h->b1);
    set_lane_f(b2, j, h->b2);
    ((int*)kind)[j] = h->kind;
    ((int*)index)[j] = h->index;
}

#if defined(HAS_SPHERES) && !defined(LANES_BY_RAY)
// surface_point for the lanes' sphere hits (sphere `sphere` at distance t along o + t d), then
// orient_normals: point, error bound and normal facing the ray, on the side `front`. Lanes
// outside `hit` get a point on sphere 0, unused.
inline void lanes_sphere_surface(const Scene* s, intL hit, intL sphere, v3 o, v3 d, floatL t, v3* p, v3* perr,
                                 v3* ng, intL* front) {
    __global const float4* rows = s->spheres;
    v3 c = gather_v3(rows, sphere);
    floatL radius = gather_f((__global const float*)rows, 4 * sphere + 3);
    v3 td = v3_scale(d, t);
    // (Other lanes measure a unit vector: their t may be infinite, and v3_length would take its
    // slow path there.)
    v3 v = v3_select(hit, v3_sub(v3_add(o, td), c), v3_make((floatL)(1.0f), (floatL)(0.0f), (floatL)(0.0f)));
    v3 q = v3_add(c, v3_scale(v, radius / v3_length(v)));
    v3 e = v3_sub(q, c);
    e = v3_make(abs_l(c.x) + abs_l(e.x), abs_l(c.y) + abs_l(e.y), abs_l(c.z) + abs_l(e.z));
    e = v3_scale(e, (floatL)(gamma_n(6)));
#ifdef cl_khr_fp64
    // surface_point's second way to the point, o + t d, where its bound is tighter.
    v3 er = v3_make(abs_l(o.x) + abs_l(td.x), abs_l(o.y) + abs_l(td.y), abs_l(o.z) + abs_l(td.z));
    er = v3_scale(er, (floatL)(gamma_n(10)));
    intL by_ray = er.x + er.y + er.z < e.x + e.y + e.z;
    q = v3_select(by_ray, v3_add(o, td), q);
    e = v3_select(by_ray, er, e);
#endif
    v3 n = v3_sub(q, c);
    n = v3_normalize(v3_make(n.x / radius, n.y / radius, n.z / radius));
    *front = v3_dot(d, n) < 0.0f;
    *ng = v3_select(*front, n, v3_neg(n));
    *p = q;
    *perr = e;
}
#endif

#ifdef HAS_PLANES
// The plane test at the lanes' width (intersect.cl instantiates it for LANES).
#if LANES == 1
#define intersect_bounded_plane_xL intersect_bounded_plane_x
#else
#define intersect_bounded_plane_xL LCAT(intersect_bounded_plane_x, LANES)
#endif

// bvh.cl's nearest_plane (TRACE_CLOSEST) for the lanes of `alive` at once: each lane's first
// plane in index order at the least distance (nearer_hit: planes come in index order, so a
// later one wins only when nearer) shortens its *tmax and goes into *plane (-1: none).
inline void lanes_nearest_planes(const Scene* s, v3 o, v3 d, intL alive, floatL* tmax, intL* plane) {
    for (int i = 0; i < s->num_planes; ++i) {
        floatL t;
        intL h = alive & intersect_bounded_plane_xL(o, d, *tmax, s->planes[2 * i], s->planes[2 * i + 1], &t);
        h = h & ((t < *tmax) | ((t == *tmax) & (*plane < 0)));
        *tmax = h ? t : *tmax;
        *plane = h ? (intL)(i) : *plane;
    }
}
#endif

// Closest hits of the rays in the lanes of `alive` (*kind PRIM_NONE on a miss and in other lanes).
inline void lanes_closest(const Scene* s, v3 o, v3 d, floatL time, intL alive, floatL* t, floatL* b1, floatL* b2,
                          intL* kind, intL* index) {
    *t = *b1 = *b2 = (floatL)(0.0f);
    *kind = (intL)(PRIM_NONE);
    *index = (intL)(0);
#ifdef LANES_BY_RAY
    FOR_EACH_LANE(j, alive) {
        Ray r = lane_ray(o, d, time, j);
        Hit h;
        if (!intersect_scene(s, &r, &h)) continue;
        set_lane_hit(t, b1, b2, kind, index, j, &h);
    }
#else
    floatL tmax = (floatL)(INFINITY);
    intL plane = (intL)(-1);
#ifdef HAS_PLANES
    lanes_nearest_planes(s, o, d, alive, &tmax, &plane);  // bvh.cl's trace_body: planes first
#endif
    RayPacket r = {o, d, tmax};
    intL prim = (intL)(-1);
    floatL pb1 = (floatL)(0.0f), pb2 = (floatL)(0.0f);
#if defined(HAS_TRIANGLES) || defined(HAS_SPHERES)  // else the tree is empty (planes alone, or nothing)
    vec3xP unused;
    trace_packet_body(s, &r, alive, TRACE_CLOSEST, &pb1, &pb2, &prim, &unused);
#endif
    intL tri = prim >= 0, sphere = prim <= -2, on_plane = !tri & !sphere & (plane >= 0);
    *kind = alive & tri ? (intL)(PRIM_TRIANGLE)
                        : (alive & sphere ? (intL)(PRIM_SPHERE) : (alive & on_plane ? (intL)(PRIM_PLANE) : (intL)(PRIM_NONE)));
    *index = tri ? prim : (sphere ? -2 - prim : (on_plane ? plane : (intL)(0)));
    *t = r.tmax;
    *b1 = pb1;
    *b2 = pb2;
#ifdef HAS_REFRACTION
    // bvh.cl's prefer_coincident_opaque for the lanes that hit a transmitting surface, their
    // jumped segments traced as one packet (planes first, lane by lane, as trace_body does).
    // First in vector form, which lanes ask (bvh.cl's may_coincide and near_contact): triangles
    // by their flag, spheres by their contact box and surface_point's point (lanes_sphere_surface,
    // the same operations), planes lane by lane below. (On cornell_caustic, whose glass sphere
    // rests on the floor, the lane-by-lane test alone cost 1.1x.)
#ifdef HAS_COINCIDENT_FLAGS
    intL asks = (intL)(0);
#ifdef HAS_TRIANGLES
    intL on_tri = *kind == PRIM_TRIANGLE;
    asks = on_tri & (gather_i(s->tri_coincident, on_tri ? *index : (intL)(0)) != 0);
#endif
#ifdef HAS_SPHERES
    intL on_sphere = *kind == PRIM_SPHERE;
    intL ball = on_sphere ? *index : (intL)(0);
    __global const float* contact = (__global const float*)s->sphere_contact;  // lo, hi: 8 floats a sphere
    on_sphere = on_sphere & (gather_f(contact, 8 * ball) <= gather_f(contact, 8 * ball + 4));
    if (ANY_L(on_sphere)) {
        v3 p, perr, ng;
        intL front;
        lanes_sphere_surface(s, on_sphere, ball, o, d, *t, &p, &perr, &ng, &front);
        v3 lo = gather_v3(s->sphere_contact, 2 * ball), hi = gather_v3(s->sphere_contact, 2 * ball + 1);
        asks = asks | (on_sphere & (p.x >= lo.x) & (p.y >= lo.y) & (p.z >= lo.z) & (p.x <= hi.x) & (p.y <= hi.y) &
                       (p.z <= hi.z));
    }
#endif
#ifdef HAS_PLANES
    asks = asks | (*kind == PRIM_PLANE);
#endif
#else
    intL asks = *kind != PRIM_NONE;
#endif
    v3 jo = o, jd = d;
    floatL jmax = (floatL)(1.0f);
    intL glass = (intL)(0), jplane = (intL)(-1);
    for (int j = 0; ANY_L(asks) && j < LANES; ++j) {
        if (!lane_i(asks, j)) continue;
        Hit h = {lane_f(*t, j), lane_f(*b1, j), lane_f(*b2, j), lane_i(*kind, j), lane_i(*index, j)};
        if (!may_coincide(s, &h)) continue;  // (asks decided triangles and spheres: this is for planes)
        Ray rj = lane_ray(o, d, time, j);
        SurfaceHit sh;
        surface_point(s, &rj, &h, &sh);
        Ray across = jumped_segment(&sh);
#ifdef HAS_PLANES
        Hit best;
        best.kind = PRIM_NONE;
        nearest_plane(s, &across, TRACE_OPAQUE, &best);
        if (best.kind == PRIM_PLANE) ((int*)&jplane)[j] = best.index;
#endif
        v3_set_lane(&jo, j, across.o);
        v3_set_lane(&jd, j, across.d);
        set_lane_f(&jmax, j, across.tmax);
        ((int*)&glass)[j] = -1;
    }
    if (ANY_L(glass)) {
        RayPacket q = {jo, jd, jmax};
        intL oprim = (intL)(-1);
        floatL ob1 = (floatL)(0.0f), ob2 = (floatL)(0.0f);
        vec3xP unused_tr;
        trace_packet_body(s, &q, glass, TRACE_OPAQUE, &ob1, &ob2, &oprim, &unused_tr);
        for (int j = 0; j < LANES; ++j) {
            int p = lane_i(oprim, j), pl = lane_i(jplane, j);
            if (!lane_i(glass, j) || (p == -1 && pl < 0)) continue;
            Hit opaque = {lane_f(q.tmax, j), lane_f(ob1, j), lane_f(ob2, j),
                          p >= 0 ? PRIM_TRIANGLE : (p <= -2 ? PRIM_SPHERE : PRIM_PLANE), p >= 0 ? p : (p <= -2 ? -2 - p : pl)};
            Ray rj = lane_ray(o, d, time, j);
            opaque.t = coincident_t(s, &rj, &opaque, lane_f(*t, j));
            set_lane_hit(t, b1, b2, kind, index, j, &opaque);
        }
    }
#endif
#endif
}

// The lanes of `alive` whose segment o + t d, t in (0, tmax], meets no surface at all.
inline intL lanes_visible(const Scene* s, v3 o, v3 d, floatL tmax, floatL time, intL alive) {
#ifdef LANES_BY_RAY
    intL seen = alive;
    FOR_EACH_LANE(j, alive) {
        Ray r = {v3_lane(o, j), v3_lane(d, j), lane_f(tmax, j), lane_f(time, j)};
        if (!unoccluded(s, r)) ((int*)&seen)[j] = 0;
    }
    return seen;
#else
#ifdef HAS_PLANES
    for (int i = 0; i < s->num_planes && ANY_L(alive); ++i) {  // any plane on the segment blocks it
        floatL tp;
        alive = alive & !intersect_bounded_plane_xL(o, d, tmax, s->planes[2 * i], s->planes[2 * i + 1], &tp);
    }
    if (!ANY_L(alive)) return alive;
#endif
    intL blocker = (intL)(-1);
#if defined(HAS_TRIANGLES) || defined(HAS_SPHERES)
    RayPacket r = {o, d, tmax};
    floatL b1, b2;
    vec3xP unused;
    trace_packet_body(s, &r, alive, TRACE_VISIBLE, &b1, &b2, &blocker, &unused);
#endif
    return alive & (blocker == -1);
#endif
}
#endif  // LANES

#ifdef LANES
// The camera rays of sample `index` through the pixels of a lane tile (the lanes of `alive`:
// film.cl's film_camera_ray, into ray[j]) and their closest hits, traced as one packet
// (lanes_closest: first[j] is the hit intersect_scene would give ray[j]).
inline void lanes_camera_hits(const Scene* s, const Camera* cam, intL pixel, intL alive, int width, uint index,
                              uint seed, int sampler, uint spp_total, Ray* ray, Hit* first) {
    v3 o = v3_splat((float3)(0.0f)), d = v3_splat((float3)(0.0f, 0.0f, 1.0f));
    floatL time = (floatL)(0.0f);
    FOR_EACH_LANE(j, alive) {
        ray[j] = film_camera_ray(cam, lane_i(pixel, j), width, index, seed, sampler, spp_total);
        v3_set_lane(&o, j, ray[j].o);
        v3_set_lane(&d, j, ray[j].d);
        set_lane_f(&time, j, ray[j].time);
    }
    floatL t, b1, b2;
    intL kind, prim;
    lanes_closest(s, o, d, time, alive, &t, &b1, &b2, &kind, &prim);
    FOR_EACH_LANE(j, alive) {
        Hit h = {lane_f(t, j), lane_f(b1, j), lane_f(b2, j), lane_i(kind, j), lane_i(prim, j)};
        first[j] = h;
    }
}
#endif
