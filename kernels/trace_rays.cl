// Ray queries over arbitrary ray buffers: closest hit per ray. Used by benchmarks (the same
// rays go through Embree) and by tests that compare traversal with brute force.
// requires: types.cl scene.cl bvh.cl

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
