// BVH traversal with a fixed-size stack (OpenCL has no recursion): closest hit for camera and
// secondary rays, the transmittance of a shadow segment (product of the transmission colours
// of everything it crosses, zero at the first opaque surface), and plain visibility of a
// segment (the path tracer's shadow rays: done at the first surface found, whichever it is).
// With transmitting materials, a closest hit on glass gives way to an opaque surface lying
// within the hit's error bound (prefer_coincident_opaque).
// requires: types.cl numerics.cl intersect.cl scene.cl

// Node records (pack_bvh in clrender/device_scene.py): a BVH_WIDTH-wide BVH (4 or 8) collapsed
// from the binary one, 8 rows of BVH_WIDTH floats per node, the children's boxes in SoA form so
// that one slab test covers all of them (slab_test_x4 or x8):
//   [0] lo.x  [1] hi.x  [2] lo.y  [3] hi.y  [4] lo.z  [5] hi.z    one lane per child
//   [6] ref (int bits): an inner child's node index, or a leaf's first index into prim_refs
//   [7] count (int bits): > 0 a leaf of that many primitives, 0 an inner child, < 0 an empty
//       slot, whose box is inverted (lo = +inf, hi = -inf) and so never entered.
// No float lane carries int bits: small ints read as floats are denormals, and arithmetic on
// them (even in an unused lane) costs a microcode assist of ~100 cycles on x86.
#ifndef BVH_WIDTH
#define BVH_WIDTH 4
#endif
#if BVH_WIDTH != 4 && BVH_WIDTH != 8
#error "BVH_WIDTH must be 4 or 8"
#endif
#define BCAT_(a, b) a##b
#define BCAT(a, b) BCAT_(a, b)
#define floatN BCAT(float, BVH_WIDTH)
#define intN BCAT(int, BVH_WIDTH)
#define vec3xN BCAT(vec3x, BVH_WIDTH)
#define slab_test_xN BCAT(slab_test_x, BVH_WIDTH)
#define BVH_NODE_SIZE (2 * BVH_WIDTH)  // float4 per record
// A visit pushes at most BVH_WIDTH - 1 children (and writes up to BVH_WIDTH slots: walk_tree's
// stacks have one to spare), and the tree is at most 30 records deep (each spans two binary
// levels at least, the binary one at most 60 deep, bvh.py MAX_DEPTH); pack_bvh checks
// (BVH_WIDTH - 1) * (depth + 1) <= BVH_STACK.
#define BVH_STACK (BVH_WIDTH == 4 ? 96 : 224)
#define TRACE_CLOSEST 0
#define TRACE_TRANSMIT 1
#define TRACE_VISIBLE 2
#define TRACE_OPAQUE 3  // closest hit among opaque primitives only (prefer_coincident_opaque)

// The modes that keep the nearest hit and shorten tmax to it.
#define TRACE_KEEPS_NEAREST(mode) ((mode) == TRACE_CLOSEST || (mode) == TRACE_OPAQUE)

// Two primitives at the same distance (a ray through a shared edge, coplanar faces, coincident
// copies of a sphere): the lexicographically smaller (t, kind, index) wins whatever order the
// traversal visits them in (kinds ordered triangle < sphere < plane), so a ray's closest hit
// does not depend on the other rays of its packet (kernels/packet.cl), on the BVH's layout, nor
// a packet path tracer's image on where its passes began. Closest-hit triangle tests accept
// triangles up to TIE_SLACK beyond the nearest distance so far (more than the scaled test's
// rounding: a tie is never refused); the sphere and plane tests compare t itself, inclusively.
#define TIE_SLACK (1.0f + 0x1p-20f)
inline bool nearer_hit(float t, int kind, int index, float best_t, const Hit* best) {
    return t < best_t || (t == best_t && (best->kind == PRIM_NONE || kind < best->kind ||
                                          (kind == best->kind && index < best->index)));
}
inline bool nearer_triangle(float t, int ref, float best_t, const Hit* best) {
    return nearer_hit(t, PRIM_TRIANGLE, ref, best_t, best);
}

// Whether material m lets light through (kt > 0): what TRACE_OPAQUE looks through.
inline bool material_transmits(const Scene* s, int m) { return max3(s->materials[m].kt.xyz) > 0.0f; }

// Multiplies *transmit by the material's transmission colour once per surface crossing.
inline bool attenuate(const Scene* s, int material, int crossings, float3* transmit) {
    float3 kt = s->materials[material].kt.xyz;
    for (int i = 0; i < crossings; ++i) *transmit *= kt;
    return max3(*transmit) > 0.0f;
}

#ifdef HAS_TRIANGLES
// Corners of triangle ref (in prim_refs slot `slot`) with their coordinates permuted for the
// ray's shear (see intersect_triangle_permuted): three scalar loads per corner at the permuted
// offsets, from the slot's copy in leaf_pos (kernels/scene.cl).
inline void triangle_permuted(const Scene* s, int ref, int slot, const Ray* ray, const RayShear* shear, float3* q0,
                              float3* q1, float3* q2) {
#ifdef HAS_MOTION
    float3 p0, p1, p2;
    triangle_vertices(s, ref, ray->time, &p0, &p1, &p2);
    *q0 = permute3(p0, shear);
    *q1 = permute3(p1, shear);
    *q2 = permute3(p2, shear);
#else
    __global const float* v = (__global const float*)(s->leaf_pos + 3 * slot);
    *q0 = (float3)(v[shear->kx], v[shear->ky], v[shear->kz]);
    *q1 = (float3)(v[4 + shear->kx], v[4 + shear->ky], v[4 + shear->kz]);
    *q2 = (float3)(v[8 + shear->kx], v[8 + shear->ky], v[8 + shear->kz]);
#endif
}
#endif

#ifdef HAS_SPHERES
inline float4 bvh_sphere(const Scene* s, int i, const Ray* ray) {
#ifdef HAS_MOTION
    return sphere_at(s, i, ray->time);
#else
    return s->spheres[i];
#endif
}
#endif

// Tests one BVH primitive; in closest (and opaque) mode it shortens ray->tmax and fills *hit.
// In transmit mode it returns false once the segment is fully blocked, in visible mode at
// any hit (the same hits closest mode reports).
// `mode` is a constant wherever this is inlined, so each mode compiles without the other.
inline __attribute__((always_inline)) bool visit_primitive(const Scene* s, int ref, int slot, Ray* ray,
                                                           const RayShear* shear, float3 op, const int mode,
                                                           Hit* hit, float3* transmit) {
#ifdef HAS_TRIANGLES
    if (ref >= 0) {
        float3 q0, q1, q2;
        triangle_permuted(s, ref, slot, ray, shear, &q0, &q1, &q2);
        float t, b1, b2;
        float reach = TRACE_KEEPS_NEAREST(mode) ? ray->tmax * TIE_SLACK : ray->tmax;
        if (intersect_triangle_permuted(op, reach, shear, q0, q1, q2, &t, &b1, &b2)) {
            if (mode == TRACE_TRANSMIT) return attenuate(s, s->tri_mat[ref], 1, transmit);
            if (mode == TRACE_VISIBLE) return false;
            if (mode == TRACE_OPAQUE && material_transmits(s, s->tri_mat[ref])) return true;
            if (!nearer_triangle(t, ref, ray->tmax, hit)) return true;
            ray->tmax = t;
            hit->t = t;
            hit->b1 = b1;
            hit->b2 = b2;
            hit->kind = PRIM_TRIANGLE;
            hit->index = ref;
        }
        return true;
    }
#endif
#ifdef HAS_SPHERES
    if (ref < 0) {
        int i = ~ref;
        float4 sp = bvh_sphere(s, i, ray);
        if (mode == TRACE_TRANSMIT) {
            float t0, t1;
            if (!sphere_roots(ray->o, ray->d, sp.xyz, sp.w, &t0, &t1)) return true;
            int n = 0;
            if (t0 > sphere_root_floor(ray->o, ray->d, sp.xyz, sp.w, t0) && t0 <= ray->tmax) ++n;
            if (t1 > sphere_root_floor(ray->o, ray->d, sp.xyz, sp.w, t1) && t1 <= ray->tmax) ++n;
            return n == 0 || attenuate(s, s->sphere_mat[i], n, transmit);
        }
        float t;
        if (intersect_sphere(ray->o, ray->d, ray->tmax, sp, &t)) {
            if (mode == TRACE_VISIBLE) return false;
            if (mode == TRACE_OPAQUE && material_transmits(s, s->sphere_mat[i])) return true;
            if (!nearer_hit(t, PRIM_SPHERE, i, ray->tmax, hit)) return true;
            ray->tmax = t;
            hit->t = t;
            hit->kind = PRIM_SPHERE;
            hit->index = i;
        }
    }
#endif
    return true;
}

// Lane `lane` of v, for the leaf's rare hit lanes (the node loop picks lanes through memory).
inline int lane_of(int4 v, int lane) { return lane == 0 ? v.x : (lane == 1 ? v.y : (lane == 2 ? v.z : v.w)); }
inline float lane_of_f(float4 v, int lane) { return as_float(lane_of(as_int4(v), lane)); }

// One corner of four triangles (rows a..d: xyz and an unused w = 0) in SoA form, its axes
// permuted for the shear.
inline float4 axis4(float4 x, float4 y, float4 z, int k) { return k == 0 ? x : (k == 1 ? y : z); }
inline vec3x4 corners4(float4 a, float4 b, float4 c, float4 d, int kx, int ky, int kz) {
    float4 x = (float4)(a.x, b.x, c.x, d.x), y = (float4)(a.y, b.y, c.y, d.y), z = (float4)(a.z, b.z, c.z, d.z);
    vec3x4 q = {axis4(x, y, z, kx), axis4(x, y, z, ky), axis4(x, y, z, kz)};
    return q;
}

#ifdef HAS_TRIANGLES
// The lanes of h whose triangle (refs) is opaque: TRACE_OPAQUE looks through the others.
inline int4 opaque_lanes(const Scene* s, int4 refs, int4 h) {
    int m[4];
    for (int j = 0; j < 4; ++j) m[j] = lane_of(h, j) && !material_transmits(s, s->tri_mat[lane_of(refs, j)]) ? -1 : 0;
    return (int4)(m[0], m[1], m[2], m[3]);
}
#endif

// Leaves with fewer primitives are tested one by one: the scalar test's early exits beat a
// mostly empty 4-wide test there.
#ifndef LEAF_WIDE_MIN
#define LEAF_WIDE_MIN 3
#endif

// Tests the primitives prim_refs[first .. first + count) of a leaf, like visit_primitive for
// each. Triangles go four at a time through the 4-wide watertight test (one lane per
// triangle, bit for bit the scalar test), which also issues all their loads at once.
inline __attribute__((always_inline)) bool visit_leaf(const Scene* s, int first, int count, Ray* ray,
                                                      const RayShear* shear, float3 op, const int mode, Hit* hit,
                                                      float3* transmit) {
#if defined(HAS_TRIANGLES) && !defined(HAS_MOTION)
    if (count < LEAF_WIDE_MIN) {
        for (int k = first; k < first + count; ++k)
            if (!visit_primitive(s, s->prim_refs[k], k, ray, shear, op, mode, hit, transmit)) return false;
        return true;
    }
    const int4 lanes = (int4)(0, 1, 2, 3);
    vec3x4 o4 = {(float4)(op.x), (float4)(op.y), (float4)(op.z)};
    vec3x4 sh4 = {(float4)(shear->sx), (float4)(shear->sy), (float4)(shear->sz)};
    int kx = shear->kx, ky = shear->ky, kz = shear->kz;
    for (int k = first; k < first + count; k += 4) {
        int n = first + count - k;  // primitives left; lanes >= n are unused
        // Unconditional loads: lanes past the end repeat the last primitive, then go unused.
        int4 refs = (int4)(s->prim_refs[k], s->prim_refs[k + (n > 1)], s->prim_refs[k + (n > 2 ? 2 : n - 1)],
                           s->prim_refs[k + (n > 3 ? 3 : n - 1)]);
        int4 used = lanes < n;
        int4 tri = used & (refs >= 0);
        // The corners from leaf_pos, in slot order (a sphere's slot holds triangle 0's, unused).
        __global const float4* r0 = s->leaf_pos + 3 * k;
        __global const float4* r1 = s->leaf_pos + 3 * (k + (n > 1));
        __global const float4* r2 = s->leaf_pos + 3 * (k + (n > 2 ? 2 : n - 1));
        __global const float4* r3 = s->leaf_pos + 3 * (k + (n > 3 ? 3 : n - 1));
        vec3x4 q0 = corners4(r0[0], r1[0], r2[0], r3[0], kx, ky, kz);
        vec3x4 q1 = corners4(r0[1], r1[1], r2[1], r3[1], kx, ky, kz);
        vec3x4 q2 = corners4(r0[2], r1[2], r2[2], r3[2], kx, ky, kz);
        float4 t4, b14, b24;
        float reach = TRACE_KEEPS_NEAREST(mode) ? ray->tmax * TIE_SLACK : ray->tmax;
        int4 h = intersect_triangle_x4(o4, sh4, (float4)(reach), q0, q1, q2, tri, &t4, &b14, &b24);
        if (mode == TRACE_OPAQUE && ANY_4(h)) h = opaque_lanes(s, refs, h);
        if (ANY_4(h)) {
            if (mode == TRACE_TRANSMIT) {
                for (int j = 0; j < 4; ++j)
                    if (lane_of(h, j) && !attenuate(s, s->tri_mat[lane_of(refs, j)], 1, transmit)) return false;
            } else if (mode == TRACE_VISIBLE) {
                return false;
            } else {
                // The nearest of the lanes hit, the lowest triangle among equals.
                float4 th = h ? t4 : (float4)(INFINITY);
                float2 m2 = th.xy < th.zw ? th.xy : th.zw;
                float m = m2.x < m2.y ? m2.x : m2.y;
                int4 at_m = h & (th == m);
                int4 rk = at_m ? refs : (int4)(INT_MAX);
                int2 r2 = rk.xy < rk.zw ? rk.xy : rk.zw;
                int ref = r2.x < r2.y ? r2.x : r2.y;
                int j = (at_m.x && refs.x == ref) ? 0 : ((at_m.y && refs.y == ref) ? 1 : ((at_m.z && refs.z == ref) ? 2 : 3));
                if (nearer_triangle(m, ref, ray->tmax, hit)) {
                    ray->tmax = m;
                    hit->t = m;
                    hit->b1 = lane_of_f(b14, j);
                    hit->b2 = lane_of_f(b24, j);
                    hit->kind = PRIM_TRIANGLE;
                    hit->index = ref;
                }
            }
        }
#ifdef HAS_SPHERES
        int4 sph = used & (refs < 0);
        if (ANY_4(sph))
            for (int j = 0; j < 4; ++j)
                if (lane_of(sph, j) && !visit_primitive(s, lane_of(refs, j), k + j, ray, shear, op, mode, hit, transmit))
                    return false;
#endif
    }
#else
    for (int k = first; k < first + count; ++k)
        if (!visit_primitive(s, s->prim_refs[k], k, ray, shear, op, mode, hit, transmit)) return false;
#endif
    return true;
}

// Sorts four ints ascending (a sorting network on swizzles: no shuffle() calls).
inline int4 sort4(int4 k) {
    int4 o = k.yxwz;
    int4 lo = k < o ? k : o, hi = k < o ? o : k;
    k = (int4)(lo.x, hi.y, lo.z, hi.w);  // (0,1) and (2,3) in order
    o = k.zwxy;
    lo = k < o ? k : o;
    hi = k < o ? o : k;
    k = (int4)(lo.x, lo.y, hi.z, hi.w);  // (0,2) and (1,3)
    o = k.xzyw;
    lo = k < o ? k : o;
    hi = k < o ? o : k;
    return (int4)(k.x, lo.y, hi.z, k.w);  // (1,2)
}

#if BVH_WIDTH == 8
// One compare-exchange layer of sort8: each lane against its partner (o, a swizzle of k) keeps
// the smaller where take_min is set, else the larger.
inline int8 exchange8(int8 k, int8 o, int8 take_min) {
    int8 lo = k < o ? k : o, hi = k < o ? o : k;
    return take_min ? lo : hi;
}

// Sorts eight ints ascending: a bitonic network of six layers on swizzles.
inline int8 sort8(int8 k) {
    k = exchange8(k, k.s10325476, (int8)(-1, 0, 0, -1, -1, 0, 0, -1));
    k = exchange8(k, k.s23016745, (int8)(-1, -1, 0, 0, 0, 0, -1, -1));
    k = exchange8(k, k.s10325476, (int8)(-1, 0, -1, 0, 0, -1, 0, -1));
    k = exchange8(k, k.s45670123, (int8)(-1, -1, -1, -1, 0, 0, 0, 0));
    k = exchange8(k, k.s23016745, (int8)(-1, -1, 0, 0, -1, -1, 0, 0));
    return exchange8(k, k.s10325476, (int8)(-1, 0, -1, 0, -1, 0, -1, 0));
}
#define LANE_IDS_N (int8)(0, 1, 2, 3, 4, 5, 6, 7)
#define HIT_BITS_N(m) MASK_BITS_8(m)
#define VECTOR_N(a) (int8)(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7])
#define LANE_N(u, j) (u).lane[j]  // through memory
#else
#define LANE_IDS_N (int4)(0, 1, 2, 3)
#define HIT_BITS_N(m) ANY_4((m) & (int4)(1, 2, 4, 8))
#define VECTOR_N(a) (int4)(a[0], a[1], a[2], a[3])
#define LANE_N(u, j) lane_of((u).v, j)  // three selects
#endif
#define COUNT_N(m) popcount(HIT_BITS_N(m))  // lanes set in a mask
#define sortN BCAT(sort, BVH_WIDTH)
#define as_intN BCAT(as_int, BVH_WIDTH)
// A node's ints as one vector and lane by lane (a union: reading a vector's lanes through an
// int pointer breaks the type rules the optimiser relies on).
typedef union {
    intN v;
    int lane[BVH_WIDTH];
} LanesN;

// The smallest of a node's sort keys (a min reduction: three levels for eight lanes, where the
// sort network takes six).
inline int min_key4(int4 k) {
    int2 m = k.xy < k.zw ? k.xy : k.zw;
    return m.x < m.y ? m.x : m.y;
}
#if BVH_WIDTH == 8
inline int min_key8(int8 k) { return min_key4(k.lo < k.hi ? k.lo : k.hi); }
#endif
#define min_keyN BCAT(min_key, BVH_WIDTH)

// Pushes all but the nearest of a node's nhit >= 2 hit children onto the stack, farthest first,
// each with its entry distance (its key with the lane bits dropped, which rounds it down: still
// a conservative bound for the skip test). Width 4: `key` is sorted ascending, misses INT_MAX
// after the hits, and children go by run-time lane through memory (a select chain on the lane
// becomes jumps that incoherent rays mispredict: 11-19% slower).
#if BVH_WIDTH == 4
inline void push_farther(int4 key, int4 child, int nhit, int* stack_code, float* stack_t, int* top) {
    int childs[4] = {child.x, child.y, child.z, child.w};
    // The farthest three by selects on nhit (a loop over the slots cost the Whitted Cornell box
    // 1.06x), written whether hit or not, nhit - 1 kept.
    int e0 = nhit == 4 ? key.w : (nhit == 3 ? key.z : key.y);
    int e1 = nhit == 4 ? key.z : key.y;
    int e2 = key.y;
    stack_code[*top] = childs[e0 & 3];
    stack_t[*top] = as_float(e0 & ~3);
    stack_code[*top + 1] = childs[e1 & 3];
    stack_t[*top + 1] = as_float(e1 & ~3);
    stack_code[*top + 2] = childs[e2 & 3];
    stack_t[*top + 2] = as_float(e2 & ~3);
    *top += nhit - 1;
}
#else
// Lanes of `v` picked by idx (0..7): one vpermd where the CPU has AVX2, else through memory.
inline int8 permute8(int8 v, int8 idx) {
#if defined(__AVX2__) && defined(__x86_64__)
    return __builtin_ia32_permvarsi256(v, idx);
#else
    LanesN u = {v};
    return (int8)(u.lane[idx.s0], u.lane[idx.s1], u.lane[idx.s2], u.lane[idx.s3], u.lane[idx.s4], u.lane[idx.s5],
                  u.lane[idx.s6], u.lane[idx.s7]);
#endif
}

// Here `key` has the misses at -1: sorted ascending and reversed, the hit children come
// farthest first, the misses after them, and all eight codes go onto the stack in two vector
// stores (slots past nhit - 1 are written, not kept; the stack has a slot to spare for them).
// Against scalar stores of slots picked by index (which the compiler had turned into gathers
// from the stack): benchmarks/bench_rays.py's mesh of 20k triangles, AMD EPYC Zen 5,
// incoherent closest hits 1.03x as many per second, coherent 1.05x.
inline void push_farther(int8 key, int8 child, int nhit, int* stack_code, float* stack_t, int* top) {
    int8 far_first = sort8(key).s76543210;
    vstore8(permute8(child, far_first & 7), 0, stack_code + *top);
    vstore8(as_float8(far_first & ~7), 0, stack_t + *top);
    *top += nhit - 1;
}
#endif

// A node's nhit >= 2 hit children (lanes `hits`, entry distances tn >= +0, codes `child`),
// ordered by entry distance, ties by lane: the key of a lane is its distance's bits (ordered
// like the floats) with the lane in the low bits. Pushes all but the nearest (push_farther)
// and returns the nearest's lane, found by a min reduction apart from the sort so that the
// next record's address need not wait for the sort.
inline int push_hit_children(intN hits, floatN tn, intN child, int nhit, int* stack_code, float* stack_t, int* top) {
    intN key = (as_intN(tn) & ~(BVH_WIDTH - 1)) | LANE_IDS_N;
    intN misses_last = hits ? key : (intN)(INT_MAX);
#if BVH_WIDTH == 8
    push_farther(hits ? key : (int8)(-1), child, nhit, stack_code, stack_t, top);
#else
    push_farther(sort4(misses_last), child, nhit, stack_code, stack_t, top);
#endif
    return min_keyN(misses_last) & (BVH_WIDTH - 1);
}

// The codes of record `code`'s children, lane by lane: an inner child's record, or ~(BVH_WIDTH *
// code + lane) for the leaf in that slot (what the walks push and decode with leaf_range).
inline intN node_children(const Scene* s, int code) {
    __global const intN* rows = (__global const intN*)(s->bvh_nodes + BVH_NODE_SIZE * code);
    return rows[7] > 0 ? ~(BVH_WIDTH * code + LANE_IDS_N) : rows[6];
}

// node_children's code of lane `lane` alone, read from the record (already in cache).
inline int child_code(const Scene* s, int code, int lane) {
    __global const int* rec = (__global const int*)(s->bvh_nodes + BVH_NODE_SIZE * code) + lane;
    return rec[7 * BVH_WIDTH] > 0 ? ~(BVH_WIDTH * code + lane) : rec[6 * BVH_WIDTH];
}

// The leaf in slot ~code (node_children's code of a leaf): its primitives are
// prim_refs[*first .. *first + *count).
inline void leaf_range(const Scene* s, int code, int* first, int* count) {
    int slot = ~code;
    __global const int* rec = (__global const int*)s->bvh_nodes + (slot / BVH_WIDTH) * (8 * BVH_WIDTH) +
                              (slot & (BVH_WIDTH - 1));  // lane `slot % BVH_WIDTH` of its record
    *first = rec[6 * BVH_WIDTH];
    *count = rec[7 * BVH_WIDTH];
}

// What trace_body returns once the whole tree was walked.
inline bool trace_result(const int mode, const Hit* hit, const float3* transmit) {
    if (mode == TRACE_TRANSMIT) return max3(*transmit) > 0.0f;
    return mode == TRACE_VISIBLE || hit->kind != PRIM_NONE;
}

#if defined(HAS_TRIANGLES) || defined(HAS_SPHERES)
// trace_body's walk of the BVH from the record `code` (0: the root; ~(BVH_WIDTH node + lane): the leaf in
// that slot), for a ray whose hit so far is *hit: the whole tree for trace_body, a subtree for
// a packet that only one ray still follows (kernels/packet.cl).
inline __attribute__((always_inline)) bool walk_tree(const Scene* s, Ray* ray, const int mode, Hit* hit,
                                                     float3* transmit, int code) {
    RayShear shear = ray_shear(ray->d);
    float3 op = permute3(ray->o, &shear);
    float3 inv_d = 1.0f / ray->d;
    bool parallel = any_parallel(inv_d);
    vec3xN oN = {(floatN)(ray->o.x), (floatN)(ray->o.y), (floatN)(ray->o.z)};
    vec3xN invN = {(floatN)(inv_d.x), (floatN)(inv_d.y), (floatN)(inv_d.z)};
    // Near plane of each axis: row 0/2/4 (lo) for a positive direction, 1/3/5 (hi) otherwise.
    int nx = inv_d.x < 0.0f, ny = 2 + (inv_d.y < 0.0f), nz = 4 + (inv_d.z < 0.0f);
    const float slack = 1.0f + 2.0f * gamma_n(3);  // entry distances carry rounding
    // Stack entries: an inner node's index, or ~(BVH_WIDTH * node + lane) for the leaf in that
    // slot, with the entry distance, skipped once a closer hit is known.
    int stack_code[BVH_STACK + 1];  // + 1: push_farther writes a slot past the last it keeps
    float stack_t[BVH_STACK + 1];
    int top = 0;
    for (;;) {
        if (code >= 0) {
            __global const floatN* n = (__global const floatN*)(s->bvh_nodes + BVH_NODE_SIZE * code);
            vec3xN near = {n[nx], n[ny], n[nz]}, far = {n[nx ^ 1], n[ny ^ 1], n[nz ^ 1]};
            floatN tn;
            intN hits = slab_test_xN(near, far, oN, invN, (floatN)(ray->tmax), parallel, &tn);
            int bits = HIT_BITS_N(hits);
            if (bits != 0) {
                int nearest;  // the lane of the nearest hit child
                if ((bits & (bits - 1)) == 0) {
                    // One child hit (the common case low in the tree): nothing to sort or push,
                    // and the next record's address waits on a bit scan alone. With the min
                    // reduction below, against sorting first (AMD EPYC Zen 5, bench_rays.py
                    // meshes): 20k triangles, incoherent 1.12x the rays/s, coherent 1.23x; 1M
                    // triangles 1.06x and 1.10x.
                    nearest = 31 - clz(bits);
                } else {
                    nearest = push_hit_children(hits, tn, node_children(s, code), popcount(bits), stack_code,
                                                stack_t, &top);
                }
                code = child_code(s, code, nearest);
                continue;
            }
        } else {
            int first, count;
            leaf_range(s, code, &first, &count);
            if (!visit_leaf(s, first, count, ray, &shear, op, mode, hit, transmit)) return false;
        }
        for (;;) {
            if (top == 0) return trace_result(mode, hit, transmit);
            --top;
            // Skip only nodes surely beyond the hit (the other modes keep tmax: nothing to skip).
            if (!TRACE_KEEPS_NEAREST(mode) || stack_t[top] <= ray->tmax * slack) break;
        }
        code = stack_code[top];
    }
}
#endif

// Walks planes and the BVH. Closest mode: returns whether anything was hit (hit filled, ray->tmax
// shortened); opaque mode the same for opaque primitives alone. Transmit mode: returns whether
// any light gets through (*transmit holds how much).
// Visible mode: returns whether nothing lies on the segment. Inlined into one function per mode
// (trace_closest_hit, trace_transmit, trace_visible, trace_closest_opaque), so the mode tests
// fold away.
#ifdef HAS_PLANES
// The planes before the tree, in index order, for the modes that keep the nearest hit: each
// plane the ray meets (an opaque one in TRACE_OPAQUE) that is nearer than *hit replaces it and
// shortens ray->tmax. (Also kernels/packet.cl's, lane by lane.)
inline void nearest_plane(const Scene* s, Ray* ray, const int mode, Hit* hit) {
    for (int i = 0; i < s->num_planes; ++i) {
        float t;
        if (intersect_bounded_plane(ray->o, ray->d, ray->tmax, s->planes[2 * i], s->planes[2 * i + 1], &t) &&
            (mode == TRACE_CLOSEST || !material_transmits(s, s->plane_mat[i])) &&
            nearer_hit(t, PRIM_PLANE, i, ray->tmax, hit)) {
            ray->tmax = t;
            hit->t = t;
            hit->kind = PRIM_PLANE;
            hit->index = i;
        }
    }
}
#endif

inline __attribute__((always_inline)) bool trace_body(const Scene* s, Ray* ray, const int mode, Hit* hit,
                                                      float3* transmit) {
    hit->kind = PRIM_NONE;
#ifdef HAS_PLANES
    if (TRACE_KEEPS_NEAREST(mode)) {
        nearest_plane(s, ray, mode, hit);
    } else {
        for (int i = 0; i < s->num_planes; ++i) {
            float t;
            if (!intersect_bounded_plane(ray->o, ray->d, ray->tmax, s->planes[2 * i], s->planes[2 * i + 1], &t))
                continue;
            if (mode == TRACE_VISIBLE) return false;
            if (!attenuate(s, s->plane_mat[i], 1, transmit)) return false;  // TRACE_TRANSMIT
        }
    }
#endif
#if defined(HAS_TRIANGLES) || defined(HAS_SPHERES)
    return walk_tree(s, ray, mode, hit, transmit, 0);
#endif
    return trace_result(mode, hit, transmit);
}

bool trace_closest_hit(const Scene* s, Ray* ray, Hit* hit) {
    float3 unused = (float3)(1.0f);
    return trace_body(s, ray, TRACE_CLOSEST, hit, &unused);
}

bool trace_transmit(const Scene* s, Ray* ray, float3* transmit) {
    Hit unused;
    return trace_body(s, ray, TRACE_TRANSMIT, &unused, transmit);
}

bool trace_visible(const Scene* s, Ray* ray) {
    Hit unused;
    float3 unused_transmit = (float3)(1.0f);
    return trace_body(s, ray, TRACE_VISIBLE, &unused, &unused_transmit);
}

#ifdef HAS_REFRACTION
bool trace_closest_opaque(const Scene* s, Ray* ray, Hit* hit) {
    float3 unused = (float3)(1.0f);
    return trace_body(s, ray, TRACE_OPAQUE, hit, &unused);
}

// Material of the primitive hit.
inline int hit_material(const Scene* s, const Hit* h) {
#ifdef HAS_TRIANGLES
    if (h->kind == PRIM_TRIANGLE) return s->tri_mat[h->index];
#endif
#ifdef HAS_SPHERES
    if (h->kind == PRIM_SPHERE) return s->sphere_mat[h->index];
#endif
#ifdef HAS_PLANES
    if (h->kind == PRIM_PLANE) return s->plane_mat[h->index];
#endif
    return 0;
}

// The segment a spawned ray jumps over at a surface point: from the origin offset_ray_origin
// gives on the side the normal faces to the one it gives on the other side. Everything on it
// lies within the point's error bound, so no ray spawned here can tell it from the surface.
inline Ray jumped_segment(const SurfaceHit* sh) {
    Ray r;
    r.o = offset_ray_origin(sh->p, sh->perr, sh->ng, sh->ng);
    r.d = offset_ray_origin(sh->p, sh->perr, sh->ng, -sh->ng) - r.o;
    r.tmax = 1.0f;
    r.time = sh->time;
    return r;
}

// The distance along `ray` of an opaque hit found across the glass point at distance t_glass.
// surface_at takes a triangle's point from its barycentrics and projects a plane's o + t d onto
// it, so the glass's t serves them; a sphere's point may be o + t d with a bound that holds for
// its own root only, so a sphere gets that root.
inline float coincident_t(const Scene* s, const Ray* ray, const Hit* opaque, float t_glass) {
#ifdef HAS_SPHERES
    float t;
    if (opaque->kind == PRIM_SPHERE && intersect_sphere(ray->o, ray->d, INFINITY, bvh_sphere(s, opaque->index, ray), &t))
        return t;
#endif
    return t_glass;
}

// Whether the hit is on a transmitting surface that an opaque one may lie on: glass planes, the
// triangles that device_scene.py's coincident_candidates found near an opaque primitive, and
// the spheres it gave a contact box (the others cannot have one on their jumped segments).
inline bool may_coincide(const Scene* s, const Hit* h) {
    if (!material_transmits(s, hit_material(s, h))) return false;
#ifdef HAS_COINCIDENT_FLAGS
#ifdef HAS_TRIANGLES
    if (h->kind == PRIM_TRIANGLE) return s->tri_coincident[h->index] != 0;
#endif
#ifdef HAS_SPHERES
    if (h->kind == PRIM_SPHERE) return s->sphere_contact[2 * h->index].x <= s->sphere_contact[2 * h->index + 1].x;
#endif
#endif
    return true;
}

// Whether the point p of a hit that may_coincide lets through lies where an opaque surface may
// be: a sphere's contact box (where it rests on the floor, say), anywhere for other shapes.
inline bool near_contact(const Scene* s, const Hit* h, float3 p) {
#if defined(HAS_COINCIDENT_FLAGS) && defined(HAS_SPHERES)
    if (h->kind == PRIM_SPHERE) {
        float3 lo = s->sphere_contact[2 * h->index].xyz, hi = s->sphere_contact[2 * h->index + 1].xyz;
        return all(p >= lo) && all(p <= hi);
    }
#endif
    return true;
}

// A transmitting surface can coincide with an opaque one (a glass face lying on a wall). Their
// distances along the ray then differ by rounding only, so either may come out first, and where
// the glass does, the ray it transmits starts past the wall (spawned beyond the hit's error
// bound) and the wall is lost. An exact-tie rule would not help: coplanar triangles' distances
// differ by an ulp or two as often as not. Instead, an opaque surface crossing the segment the
// spawned rays jump over is the surface the ray meets: it replaces the hit (at the same point,
// within the glass point's error bound).
void prefer_coincident_opaque(const Scene* s, const Ray* ray, Hit* hit) {
    SurfaceHit sh;
    surface_point(s, ray, hit, &sh);
    if (!near_contact(s, hit, sh.p)) return;
    Ray across = jumped_segment(&sh);
    Hit opaque;
    if (!trace_closest_opaque(s, &across, &opaque)) return;
    opaque.t = coincident_t(s, ray, &opaque, hit->t);
    *hit = opaque;
}
#endif

// Closest hit along the ray (with an opaque surface preferred over glass lying on it).
inline bool intersect_scene(const Scene* s, Ray* ray, Hit* hit) {
    if (!trace_closest_hit(s, ray, hit)) return false;
#ifdef HAS_REFRACTION
    if (may_coincide(s, hit)) prefer_coincident_opaque(s, ray, hit);
#endif
    return true;
}

// Fraction of light passing along the segment: 0 if anything opaque lies on it, otherwise the
// product of the transmission colours crossed (coloured shadows, slides 19-20 of the notes).
inline float3 transmittance(const Scene* s, Ray ray) {
    float3 transmit = (float3)(1.0f);
    return trace_transmit(s, &ray, &transmit) ? transmit : (float3)(0.0f);
}

// Whether nothing at all lies on the segment (opaque or not).
inline bool unoccluded(const Scene* s, Ray ray) { return trace_visible(s, &ray); }
