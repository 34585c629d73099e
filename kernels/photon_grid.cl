// Photon maps on the device: a hashed uniform grid built by sorting (cell key, photon index)
// pairs (facts.md: the usual GPU structure for radius queries), and its lookups.
//
//   1. grid_keys: every photon's cell (floor of (p - origin) / cell) hashed to a bucket of a
//      power-of-two table, by blocks of 4 x 4 x 4 cells (grid_bucket); the pairs (bucket, index).
//   2. radix_histogram / radix_scatter: a stable LSD radix sort of the pairs, 4 bits a pass.
//      Each work-item owns one block of the array: it counts the block's digits, the counts of
//      all blocks (digit-major) are prefix-summed, and it scatters its block in order, so the
//      sort is stable and the result does not depend on the device or on the work-item count.
//   3. grid_starts: bucket b's photons are [start[b], start[b + 1]); start is the exclusive prefix
//      sum of the bucket histogram, read off the sorted keys at their boundaries (each table
//      entry is written by exactly one work-item: no atomics, deterministic).
//   4. grid_reorder: the photon records gathered into bucket order, so a lookup reads a bucket's
//      photons contiguously and no index array is kept.
//
// Photon records, structure of arrays (28 bytes a photon):
//   pos   3 floats            world position
//   flux  4 halfs             rgb flux relative to the map's scale, and the photon's PHOTON_* type
//   dir   1 uint              octahedral direction towards where the photon came from, 2 x 16 bits
//   nrm   1 uint              octahedral geometric normal of its surface, on the side it arrived from
// The records of a map are sorted; a map adds table + 1 uints of bucket starts.
//
// A lookup of radius r visits the cells overlapping the box [p - r, p + r] (2 x 2 x 2 when the
// cell is 2 r, at most 3 x 3 x 3 while r <= cell), each distinct bucket once: buckets shared by
// colliding cells are not read twice, photons of other cells in a visited bucket fail the distance
// test. The box is widened by a few ulps so every photon that passes photon_dist2 <= r^2 lies in a
// visited cell, including photons exactly on cell borders.
// requires: types.cl sampling.cl

#define PHOTON_DIRECT 0    // first hit after the light (direct illumination)
#define PHOTON_CAUSTIC 1   // light, one or more specular bounces, then this surface
#define PHOTON_INDIRECT 2  // at least one non-specular bounce before
#define GRID_MAX_BUCKETS 27

// ------------------------------------------------------------------------------------------
// Octahedral unit vectors in 2 x 16 bits (Cigolle et al. 2014).

inline float2 oct_wrap(float2 v) {
    return (1.0f - fabs(v.yx)) * (float2)(v.x >= 0.0f ? 1.0f : -1.0f, v.y >= 0.0f ? 1.0f : -1.0f);
}

uint oct_encode(float3 d) {
    float3 a = fabs(d);
    float l1 = a.x + a.y + a.z;
    if (!(l1 > 0.0f)) return 0x80008000u;  // (0, 0, 1) after decoding
    float2 p = d.xy / l1;
    if (d.z < 0.0f) p = oct_wrap(p);
    uint2 q = convert_uint2_sat_rte(clamp(p * 0.5f + 0.5f, 0.0f, 1.0f) * 65535.0f);
    return q.x | (q.y << 16);
}

float3 oct_decode(uint bits) {
    float2 p = (float2)((float)(bits & 0xffffu), (float)(bits >> 16)) * (2.0f / 65535.0f) - 1.0f;
    float3 n = (float3)(p, 1.0f - fabs(p.x) - fabs(p.y));
    if (n.z < 0.0f) n.xy = oct_wrap(n.xy);
    return normalize(n);
}

// ------------------------------------------------------------------------------------------
// The grid: origin, cell size and table mask (table size - 1), shared by build and lookups.

typedef struct {
    __global const float* pos;
    __global const half* flux;
    __global const uint* dir;
    __global const uint* nrm;
    __global const uint* start;  // mask + 2 entries
    float3 origin;
    float inv_cell;
    float cell;
    uint mask;
    uint count;
    float scale;  // W per unit of stored flux: the map's power scale over the paths emitted
} PhotonMap;

// Kernel parameters of one map called `n`, and the PhotonMap built from them.
#define PHOTON_MAP_PARAMS(n)                                                                    \
    __global const float *n##_pos, __global const half *n##_flux, __global const uint *n##_dir, \
        __global const uint *n##_nrm, __global const uint *n##_start, float4 n##_grid, uint n##_mask, uint n##_count, float n##_scale
#define PHOTON_MAP_INIT(m, n)                                                                   \
    PhotonMap m;                                                                                \
    m.pos = n##_pos;                                                                            \
    m.flux = n##_flux;                                                                          \
    m.dir = n##_dir;                                                                            \
    m.nrm = n##_nrm;                                                                            \
    m.start = n##_start;                                                                        \
    m.origin = n##_grid.xyz;                                                                    \
    m.cell = n##_grid.w;                                                                        \
    m.inv_cell = 1.0f / n##_grid.w;                                                             \
    m.mask = n##_mask;                                                                          \
    m.count = n##_count;                                                                        \
    m.scale = n##_scale;

#define GRID_COORD_LIMIT 1073741824.0f  // 2^30: far-away points clamp instead of overflowing

inline int3 grid_cell(float3 origin, float inv_cell, float3 p) {
    float3 c = floor((p - origin) * inv_cell);
    c = clamp(c, (float3)(-GRID_COORD_LIMIT), (float3)(GRID_COORD_LIMIT));
    return convert_int3(c);
}

// A cell's bucket: the hash of its block of 4 x 4 x 4 cells, then the cell's place in the block
// (x fastest), so the buckets of neighbouring cells, whose photons a lookup reads together, lie
// side by side in the start table and their photons side by side in the sorted records.
// Tables have at least 2^10 buckets (photon_map.py MIN_TABLE_BITS), so no two cells of a block
// share one. (Cells as uint: a negative coordinate wraps, the same way in builds and lookups.)
inline uint grid_bucket(int3 c, uint mask) {
    uint3 u = as_uint3(c);
    uint3 b = u >> 2u, l = u & 3u;
    uint block = hash_u32(b.x ^ hash_u32(b.y ^ hash_u32(b.z * 0x9e3779b9u)));
    return ((block << 6) | (l.z << 4) | (l.y << 2) | l.x) & mask;
}

inline float photon_dist2(float3 a, float3 b) {
    float3 d = a - b;
    return d.x * d.x + d.y * d.y + d.z * d.z;
}

inline float3 photon_position(const PhotonMap* m, uint i) { return vload3(i, m->pos); }

// Iterates the photon indices of the buckets a query box touches (each bucket once).
typedef struct {
    int3 lo, hi, c;
    uint buckets[GRID_MAX_BUCKETS];
    int nb;
    uint i, end;
    bool done;
} GridIter;

void grid_begin(const PhotonMap* m, float3 p, float r, GridIter* it) {
    float3 slack = r + (fabs(p) + r) * 1e-6f;  // see the header: the box holds every photon within r
    it->lo = grid_cell(m->origin, m->inv_cell, p - slack);
    it->hi = grid_cell(m->origin, m->inv_cell, p + slack);
    it->hi = min(it->hi, it->lo + 2);  // r <= cell keeps this a no-op (host contract)
    it->c = it->lo;
    it->nb = 0;
    it->i = it->end = 0;
    it->done = m->count == 0 || !(r >= 0.0f);
}

bool grid_next(const PhotonMap* m, GridIter* it, uint* index) {
    for (;;) {
        if (it->i < it->end) {
            *index = it->i++;
            return true;
        }
        if (it->done) return false;
        uint b = grid_bucket(it->c, m->mask);
        // Next cell, x fastest.
        if (it->c.x < it->hi.x) {
            it->c.x++;
        } else if (it->c.y < it->hi.y) {
            it->c.x = it->lo.x;
            it->c.y++;
        } else if (it->c.z < it->hi.z) {
            it->c.x = it->lo.x;
            it->c.y = it->lo.y;
            it->c.z++;
        } else {
            it->done = true;
        }
        bool seen = false;
        for (int k = 0; k < it->nb; ++k) seen = seen || it->buckets[k] == b;
        if (seen) continue;
        it->buckets[it->nb++] = b;
        it->i = m->start[b];
        it->end = m->start[b + 1];
    }
}

// ------------------------------------------------------------------------------------------
// Build kernels.

__kernel void grid_keys(__global const float* pos, uint n, float4 grid, uint mask, __global uint* keys,
                        __global uint* vals) {
    uint i = get_global_id(0);
    if (i >= n) return;
    keys[i] = grid_bucket(grid_cell(grid.xyz, 1.0f / grid.w, vload3(i, pos)), mask);
    vals[i] = i;
}

#define RADIX_BITS 4
#define RADIX_DIGITS 16

// hist[d * nblocks + b]: how many keys of block b have digit d.
__kernel void radix_histogram(__global const uint* keys, uint n, uint shift, uint block, uint nblocks,
                              __global uint* hist) {
    uint b = get_global_id(0);
    if (b >= nblocks) return;
    uint count[RADIX_DIGITS];
    for (int d = 0; d < RADIX_DIGITS; ++d) count[d] = 0;
    uint lo = b * block, hi = min(n, lo + block);
    for (uint i = lo; i < hi; ++i) count[(keys[i] >> shift) & (RADIX_DIGITS - 1)]++;
    for (int d = 0; d < RADIX_DIGITS; ++d) hist[d * nblocks + b] = count[d];
}

// offsets: the exclusive prefix sum of hist; block b writes its digit-d keys from offsets[d * nblocks + b].
__kernel void radix_scatter(__global const uint* keys, __global const uint* vals, uint n, uint shift, uint block,
                            uint nblocks, __global const uint* offsets, __global uint* keys_out,
                            __global uint* vals_out) {
    uint b = get_global_id(0);
    if (b >= nblocks) return;
    uint at[RADIX_DIGITS];
    for (int d = 0; d < RADIX_DIGITS; ++d) at[d] = offsets[d * nblocks + b];
    uint lo = b * block, hi = min(n, lo + block);
    for (uint i = lo; i < hi; ++i) {
        uint k = keys[i];
        uint slot = at[(k >> shift) & (RADIX_DIGITS - 1)]++;
        keys_out[slot] = k;
        vals_out[slot] = vals[i];
    }
}

// Exclusive prefix sums of n uints in chunks of `chunk`: scan_sums writes each chunk's total,
// those are scanned (recursively, by the host), then scan_apply rewrites every chunk in place.
__kernel void scan_sums(__global const uint* data, uint n, uint chunk, __global uint* sums) {
    uint c = get_global_id(0);
    uint lo = c * chunk;
    if (lo >= n) return;
    uint hi = min(n, lo + chunk), s = 0;
    for (uint i = lo; i < hi; ++i) s += data[i];
    sums[c] = s;
}

__kernel void scan_apply(__global uint* data, uint n, uint chunk, __global const uint* offsets) {
    uint c = get_global_id(0);
    uint lo = c * chunk;
    if (lo >= n) return;
    uint hi = min(n, lo + chunk), s = offsets[c];
    for (uint i = lo; i < hi; ++i) {
        uint v = data[i];
        data[i] = s;
        s += v;
    }
}

// start[b] = first sorted index whose key is >= b, for b in [0, mask + 1]; work-item i <= n fills
// the buckets between key[i - 1] (exclusive) and key[i] (inclusive), key[-1] = -1, key[n] = table.
__kernel void grid_starts(__global const uint* sorted_keys, uint n, uint mask, __global uint* start) {
    uint i = get_global_id(0);
    if (i > n) return;
    long prev = i == 0 ? -1 : (long)sorted_keys[i - 1];
    long cur = i == n ? (long)mask + 1 : (long)sorted_keys[i];
    for (long b = prev + 1; b <= cur; ++b) start[b] = i;
}

// Gathers the records into sorted order (vals: the sorted photon indices).
__kernel void grid_reorder(__global const uint* vals, uint n, __global const float* pos, __global const half* flux,
                           __global const uint* dir, __global const uint* nrm, __global float* pos_out,
                           __global half* flux_out, __global uint* dir_out, __global uint* nrm_out) {
    uint i = get_global_id(0);
    if (i >= n) return;
    uint j = vals[i];
    vstore3(vload3(j, pos), i, pos_out);
    vstore_half4(vload_half4(j, flux), i, flux_out);  // exact: halfs to float and back
    dir_out[i] = dir[j];
    nrm_out[i] = nrm[j];
}

// ------------------------------------------------------------------------------------------
// Test and diagnostics kernels: the neighbours of each query by the grid and by brute force.

// Up to cap sorted-array indices of the photons within r[q] of query q; count[q] is the total.
__kernel void grid_query_list(PHOTON_MAP_PARAMS(map), __global const float4* queries, uint nq, uint cap,
                              __global uint* out, __global uint* count) {
    uint q = get_global_id(0);
    if (q >= nq) return;
    PHOTON_MAP_INIT(m, map);
    float4 qr = queries[q];
    float r2 = qr.w * qr.w;
    GridIter it;
    grid_begin(&m, qr.xyz, qr.w, &it);
    uint i, k = 0;
    while (grid_next(&m, &it, &i)) {
        if (photon_dist2(photon_position(&m, i), qr.xyz) <= r2) {
            if (k < cap) out[q * cap + k] = i;
            ++k;
        }
    }
    count[q] = k;
}

__kernel void brute_query_list(__global const float* pos, uint n, __global const float4* queries, uint nq, uint cap,
                               __global uint* out, __global uint* count) {
    uint q = get_global_id(0);
    if (q >= nq) return;
    float4 qr = queries[q];
    float r2 = qr.w * qr.w;
    uint k = 0;
    for (uint i = 0; i < n; ++i) {
        if (photon_dist2(vload3(i, pos), qr.xyz) <= r2) {
            if (k < cap) out[q * cap + k] = i;
            ++k;
        }
    }
    count[q] = k;
}
