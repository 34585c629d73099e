// Photon spacing: how far a photon's nearest neighbours lie, from which the photon methods pick
// their automatic lookup radius (clrender/photon_map.py neighbour_radius). The host draws a
// random subset of a map's photons and a few query photons among them; per query, the keep-th
// smallest squared distance to the subset's points (the query itself among them, at distance
// 0). Brute force, every query against every point: 2048 queries x 16384 points are 33.5M
// distances, which numpy took 0.22-0.27 s a render for (half of a 128x128 photon render).
//
// Squared distances round as written, ((dx^2 + dy^2) + dz^2) in float32 (FP_CONTRACT is off),
// so every device and numpy's float32 arithmetic give the same bits, and the keep-th smallest
// value does not depend on the order the points are visited in.
// requires: types.cl

#define SPACING_KEEP_MAX 16  // the most neighbours a query keeps (neighbour_radius takes 9)

// The subset as three coordinate arrays (x, then y, then z) of `padded` floats each, a multiple
// of 4 so that a query takes four points per step; points past n are at +infinity, infinitely
// far from any query (or NaN away, from one at infinity: never nearer either).
__kernel void spacing_gather(__global const float* pos, __global const int* pick, int n, int padded,
                             __global float* coords) {
    int j = get_global_id(0);
    if (j >= padded) return;
    int i = j < n ? pick[j] : 0;
    coords[j] = j < n ? pos[3 * i] : INFINITY;
    coords[padded + j] = j < n ? pos[3 * i + 1] : INFINITY;
    coords[2 * padded + j] = j < n ? pos[3 * i + 2] : INFINITY;
}

// Puts d among the keep smallest values so far (best, ascending), if it is smaller than the
// largest of them.
inline void keep_smallest(float* best, int keep, float d) {
    if (!(d < best[keep - 1])) return;
    int k = keep - 1;
    for (; k > 0 && best[k - 1] > d; --k) best[k] = best[k - 1];
    best[k] = d;
}

// For query i (subset point queries[i]), the keep-th smallest squared distance to the subset's
// points (1 <= keep <= min(n, SPACING_KEEP_MAX)), four points a step. After the first points
// few come nearer than the keep-th so far, so the insertion rarely runs.
__kernel void spacing_kth(__global const float* coords, int padded, __global const int* queries, int nq, int keep,
                          __global float* kth) {
    int i = get_global_id(0);
    if (i >= nq) return;
    int qi = queries[i];
    float4 qx = (float4)(coords[qi]), qy = (float4)(coords[padded + qi]), qz = (float4)(coords[2 * padded + qi]);
    // (padded is a multiple of 4: each array starts 16-byte aligned)
    __global const float4 *xs = (__global const float4*)coords, *ys = (__global const float4*)(coords + padded),
                          *zs = (__global const float4*)(coords + 2 * padded);
    float best[SPACING_KEEP_MAX];
    for (int k = 0; k < keep; ++k) best[k] = INFINITY;
    for (int g = 0; g < padded / 4; ++g) {
        float4 dx = qx - xs[g], dy = qy - ys[g], dz = qz - zs[g];
        float4 d = (dx * dx + dy * dy) + dz * dz;
        int4 nearer = d < (float4)(best[keep - 1]);
        if (!(nearer.x | nearer.y | nearer.z | nearer.w)) continue;
        keep_smallest(best, keep, d.x);
        keep_smallest(best, keep, d.y);
        keep_smallest(best, keep, d.z);
        keep_smallest(best, keep, d.w);
    }
    kth[i] = best[keep - 1];
}
