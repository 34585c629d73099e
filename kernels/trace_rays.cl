// Ray queries over arbitrary ray buffers: closest hit and transmittance per ray, one ray per
// work-item, and with -DRAY_PACKET=8/16 the same queries for packets of rays (kernels/packet.cl).
// Used by benchmarks (the same rays go through Embree) and by tests that compare traversal
// with brute force.
// requires: types.cl scene.cl bvh.cl packet.cl

// hits[i] = (t, b1, b2, as_float(prim)) with prim = -1 on a miss, else the BVH reference
// (>= 0 triangle, < -1 sphere as ~ref, plane as -(1 << 30) - index).
__kernel void trace_closest(SCENE_PARAMS, __global const float4* origins, __global const float4* dirs,
                            int count, __global float4* hits) {
    int i = get_global_id(0);
    if (i >= count) return;
    SCENE_INIT(s);
    Ray r;
    r.o = origins[i].xyz;
    r.d = dirs[i].xyz;
    r.tmax = INFINITY;
    r.time = 0.0f;
    Hit h;
    int prim = -1;
    if (intersect_scene(&s, &r, &h)) {
        prim = h.kind == PRIM_TRIANGLE ? h.index : (h.kind == PRIM_SPHERE ? ~h.index : -(1 << 30) - h.index);
    } else {
        h.t = INFINITY;
        h.b1 = h.b2 = 0.0f;
    }
    hits[i] = (float4)(h.t, h.b1, h.b2, as_float(prim));
}

// Transmittance of each segment (0, dirs[i].w] (kernels/bvh.cl transmittance): out[i].xyz.
__kernel void trace_transmittance(SCENE_PARAMS, __global const float4* origins, __global const float4* dirs, int count,
                                  __global float4* out) {
    int i = get_global_id(0);
    if (i >= count) return;
    SCENE_INIT(s);
    Ray r;
    r.o = origins[i].xyz;
    r.d = dirs[i].xyz;
    r.tmax = dirs[i].w;
    r.time = 0.0f;
    out[i] = (float4)(transmittance(&s, r), 0.0f);
}

#ifdef RAY_PACKET
// Both queries with RAY_PACKET rays per work-item (kernels/packet.cl): launch
// ceil(count / RAY_PACKET) work-items; work-item i takes rays RAY_PACKET * i onwards, so
// neighbouring rays (pixels of a tile, shadow rays to one light) should be adjacent.
#if defined(HAS_SPHERES) || defined(HAS_PLANES) || defined(HAS_MOTION)
#define PACKET_FALLBACK  // packets cover triangles only: trace each ray alone
#endif

__kernel void trace_closest_packet(SCENE_PARAMS, __global const float4* origins, __global const float4* dirs,
                                   int count, __global float4* hits) {
    int first = get_global_id(0) * RAY_PACKET;
    if (first >= count) return;
    SCENE_INIT(s);
#ifdef PACKET_FALLBACK
    for (int i = first; i < first + RAY_PACKET && i < count; ++i) {
        Ray r;
        r.o = origins[i].xyz;
        r.d = dirs[i].xyz;
        r.tmax = INFINITY;
        r.time = 0.0f;
        Hit h;
        int prim = -1;
        if (intersect_scene(&s, &r, &h)) {
            prim = h.kind == PRIM_TRIANGLE ? h.index : (h.kind == PRIM_SPHERE ? ~h.index : -(1 << 30) - h.index);
        } else {
            h.t = INFINITY;
            h.b1 = h.b2 = 0.0f;
        }
        hits[i] = (float4)(h.t, h.b1, h.b2, as_float(prim));
    }
#else
    intP alive;
    RayPacket r = load_packet(origins, dirs, first, count, false, &alive);
    floatP b1 = 0.0f, b2 = 0.0f;
    intP prim = -1;
    vec3xP unused;
    trace_packet_body(&s, &r, alive, TRACE_CLOSEST, &b1, &b2, &prim, &unused);
    float* t = (float*)&r.tmax;
    float* u = (float*)&b1;
    float* v = (float*)&b2;
    int* p = (int*)&prim;
    for (int j = 0; j < RAY_PACKET && first + j < count; ++j) {
        Hit h = {t[j], u[j], v[j], PRIM_TRIANGLE, p[j]};
#ifdef HAS_REFRACTION
        // What intersect_scene adds to the closest hit: glass lying on an opaque surface gives way.
        if (p[j] >= 0 && may_coincide(&s, &h)) {
            Ray rj;
            rj.o = origins[first + j].xyz;
            rj.d = dirs[first + j].xyz;
            rj.tmax = INFINITY;
            rj.time = 0.0f;
            prefer_coincident_opaque(&s, &rj, &h);
        }
#endif
        hits[first + j] = p[j] >= 0 ? (float4)(h.t, h.b1, h.b2, as_float(h.index)) : (float4)(INFINITY, 0.0f, 0.0f, as_float(-1));
    }
#endif
}

__kernel void trace_transmittance_packet(SCENE_PARAMS, __global const float4* origins, __global const float4* dirs,
                                    int count, __global float4* out) {
    int first = get_global_id(0) * RAY_PACKET;
    if (first >= count) return;
    SCENE_INIT(s);
#ifdef PACKET_FALLBACK
    for (int i = first; i < first + RAY_PACKET && i < count; ++i) {
        Ray r;
        r.o = origins[i].xyz;
        r.d = dirs[i].xyz;
        r.tmax = dirs[i].w;
        r.time = 0.0f;
        out[i] = (float4)(transmittance(&s, r), 0.0f);
    }
#else
    intP alive;
    RayPacket r = load_packet(origins, dirs, first, count, true, &alive);
    floatP b1, b2;
    intP prim;
    vec3xP tr = {(floatP)(1.0f), (floatP)(1.0f), (floatP)(1.0f)};
    trace_packet_body(&s, &r, alive, TRACE_TRANSMIT, &b1, &b2, &prim, &tr);
    float* x = (float*)&tr.x;
    float* y = (float*)&tr.y;
    float* z = (float*)&tr.z;
    for (int j = 0; j < RAY_PACKET && first + j < count; ++j) out[first + j] = (float4)(x[j], y[j], z[j], 0.0f);
#endif
}
#endif
