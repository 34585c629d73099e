// Rasterisation (slides 36, 40): triangles are transformed to homogeneous clip space, clipped
// there against the near plane and a guard band around the screen (Sutherland-Hodgman on the
// homogeneous coordinates, so nothing behind the eye is ever divided by w), snapped to 1/16384
// pixel, binned into per-tile lists and rasterised tile by tile with exact 64-bit edge
// functions and a top-left fill rule (a pixel on an edge shared by two triangles belongs to
// exactly one). Depth is resolved per pixel; each pixel keeps the nearest primitive.
//
// Attributes are interpolated hyperbolically (slides 53-62): with screen-space barycentrics
// l_i, a quantity a_i at the vertices is sum(l_i a_i / w_i) / sum(l_i / w_i). The G-buffer keeps
// the barycentrics (b1, b2) of the ORIGINAL triangle interpolated that way: every attribute
// (position, normal, uv) is an affine function of them, so this is the same as interpolating
// s/w, t/w and 1/w of each and dividing. RASTER_AFFINE interpolates l_i a_i instead (the
// distorted textures of slide 54).
//
// Infinite planes, and in the hybrid method spheres, are "exact" primitives: binned by their
// screen bounds and resolved per pixel by the same ray intersection the ray tracers use
// (kernels/intersect.cl), so their visibility and depth are exact.
//
// The same kernels render camera views (perspective) and shadow maps (perspective cube faces
// from point lights, orthographic views from directional lights).
// requires: types.cl numerics.cl intersect.cl sampling.cl camera.cl film.cl

#define RASTER_TILE 8          // tiles are RASTER_TILE x RASTER_TILE pixels: one work-group each
#define RASTER_SUBPIXEL 16384.0f  // fixed-point vertex positions: 14 bits below the pixel (about float precision)
#define RASTER_GUARD 64.0f     // guard band (pixels) beyond the screen that triangles are clipped to
#define RASTER_MAX_POLY 9      // a triangle clipped by 5 planes has at most 8 vertices

// One view: world -> clip space, and the ray through each pixel (for exact primitives).
typedef struct {
    float4 m[4];    // rows: x, y (pixels after / w, row 0 at the top), z, w; w = view depth (perspective)
    float4 ray_o;   // ray origin at pixel position (0, 0) ...
    float4 ray_ox;  // ... plus px ray_ox + py ray_oy
    float4 ray_oy;
    float4 ray_d;   // direction at (0, 0), plus px ray_dx + py ray_dy
    float4 ray_dx;
    float4 ray_dy;
    int4 size;      // width, height, 1 orthographic (view depth = z) / 0 perspective (view depth = w), tiles across
    float4 params;  // x: near view depth
} View;

// A primitive ready to rasterise: a clipped screen-space triangle, or an exact primitive.
typedef struct {
    int4 v01;    // x0, y0, x1, y1 in 1/RASTER_SUBPIXEL pixels (triangles, counter-clockwise in y-down)
    int4 v2k;    // x2, y2, kind (PRIM_*), index (the scene's triangle, sphere or plane)
    float4 iw;   // per vertex 1 / w (1 for orthographic views); w: 1 for exact primitives
    float4 vd;   // per vertex view depth
    float4 b1;   // per vertex barycentric b1 of the original triangle
    float4 b2;   // per vertex b2
    int4 bbox;   // inclusive pixel bounds x0, y0, x1, y1
} RasterPrim;

inline float view_depth(__global const View* v, float3 p) {
    float4 ph = (float4)(p, 1.0f);
    return v->size.z ? dot(v->m[2], ph) : dot(v->m[3], ph);
}

inline Ray view_ray(__global const View* v, float px, float py) {
    Ray r;
    r.o = v->ray_o.xyz + px * v->ray_ox.xyz + py * v->ray_oy.xyz;
    r.d = normalize(v->ray_d.xyz + px * v->ray_dx.xyz + py * v->ray_dy.xyz);
    r.tmax = INFINITY;
    r.time = 0.0f;
    return r;
}

// ---------------------------------------------------------------------------- clipping

typedef struct {
    float4 c;   // clip coordinates
    float2 b;   // barycentrics (b1, b2) of the original triangle
    float v;    // view depth
} ClipVertex;

// Signed distance to clip plane k (>= 0 inside): near, then the four guard-band sides.
inline float clip_distance(__global const View* view, const ClipVertex* p, int k) {
    float w = p->c.w;
    float W = (float)view->size.x, H = (float)view->size.y;
    if (k == 0) return p->v - view->params.x;
    if (k == 1) return p->c.x + RASTER_GUARD * w;
    if (k == 2) return (W + RASTER_GUARD) * w - p->c.x;
    if (k == 3) return p->c.y + RASTER_GUARD * w;
    return (H + RASTER_GUARD) * w - p->c.y;
}

// Sutherland-Hodgman against one plane; returns the new vertex count.
int clip_polygon(__global const View* view, ClipVertex* in, int n, ClipVertex* out, int k) {
    int m = 0;
    for (int i = 0; i < n; ++i) {
        ClipVertex a = in[i], b = in[(i + 1) % n];
        float da = clip_distance(view, &a, k), db = clip_distance(view, &b, k);
        if (da >= 0.0f) out[m++] = a;
        if ((da >= 0.0f) != (db >= 0.0f)) {
            float t = da / (da - db);
            ClipVertex x;
            x.c = a.c + (b.c - a.c) * t;
            x.b = a.b + (b.b - a.b) * t;
            x.v = a.v + (b.v - a.v) * t;
            out[m++] = x;
        }
    }
    return m;
}

inline long edge_fn(long ax, long ay, long bx, long by, long px, long py) {
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax);
}

// Transforms, clips and snaps input triangle i; appends its pieces to prims (from *count on).
__kernel void raster_setup_triangles(__global const View* view, __global const float4* tri_pos,
                                     __global const int2* tri_src, int n, __global RasterPrim* prims,
                                     __global int* count, int capacity) {
    int i = get_global_id(0);
    if (i >= n) return;
    ClipVertex a[RASTER_MAX_POLY], b[RASTER_MAX_POLY];
    for (int k = 0; k < 3; ++k) {
        float4 p = (float4)(tri_pos[3 * i + k].xyz, 1.0f);
        a[k].c = (float4)(dot(view->m[0], p), dot(view->m[1], p), dot(view->m[2], p), dot(view->m[3], p));
        a[k].b = k == 0 ? (float2)(0.0f, 0.0f) : (k == 1 ? (float2)(1.0f, 0.0f) : (float2)(0.0f, 1.0f));
        a[k].v = view->size.z ? a[k].c.z : a[k].c.w;
    }
    int nv = 3;
    for (int k = 0; k < 5 && nv >= 3; ++k) {
        // Ping-pong between the two arrays; the result of the last plane ends up in `a`.
        if (k & 1) nv = clip_polygon(view, b, nv, a, k);
        else nv = clip_polygon(view, a, nv, b, k);
    }
    if (nv < 3) return;
    ClipVertex* poly = b;  // 5 planes: the last (k = 4) wrote into b
    int W = view->size.x, H = view->size.y;
    int2 src = tri_src[i];
    long fx[RASTER_MAX_POLY], fy[RASTER_MAX_POLY];
    for (int k = 0; k < nv; ++k) {
        float iw = 1.0f / poly[k].c.w;
        fx[k] = (long)rint(poly[k].c.x * iw * RASTER_SUBPIXEL);
        fy[k] = (long)rint(poly[k].c.y * iw * RASTER_SUBPIXEL);
    }
    for (int k = 1; k + 1 < nv; ++k) {  // fan from vertex 0: the polygon is convex
        int j0 = 0, j1 = k, j2 = k + 1;
        long area = edge_fn(fx[j0], fy[j0], fx[j1], fy[j1], fx[j2], fy[j2]);
        if (area == 0) continue;
        if (area < 0) {  // make every triangle counter-clockwise (in y-down screen space)
            int t = j1;
            j1 = j2;
            j2 = t;
        }
        RasterPrim r;
        r.v01 = (int4)((int)fx[j0], (int)fy[j0], (int)fx[j1], (int)fy[j1]);
        r.v2k = (int4)((int)fx[j2], (int)fy[j2], src.x, src.y);
        r.iw = (float4)(1.0f / poly[j0].c.w, 1.0f / poly[j1].c.w, 1.0f / poly[j2].c.w, 0.0f);
        r.vd = (float4)(poly[j0].v, poly[j1].v, poly[j2].v, 0.0f);
        r.b1 = (float4)(poly[j0].b.x, poly[j1].b.x, poly[j2].b.x, 0.0f);
        r.b2 = (float4)(poly[j0].b.y, poly[j1].b.y, poly[j2].b.y, 0.0f);
        long x0 = min(fx[j0], min(fx[j1], fx[j2])), x1 = max(fx[j0], max(fx[j1], fx[j2]));
        long y0 = min(fy[j0], min(fy[j1], fy[j2])), y1 = max(fy[j0], max(fy[j1], fy[j2]));
        int px0 = max((int)floor((float)x0 / RASTER_SUBPIXEL), 0), py0 = max((int)floor((float)y0 / RASTER_SUBPIXEL), 0);
        int px1 = min((int)floor((float)x1 / RASTER_SUBPIXEL), W - 1), py1 = min((int)floor((float)y1 / RASTER_SUBPIXEL), H - 1);
        if (px0 > px1 || py0 > py1) continue;
        r.bbox = (int4)(px0, py0, px1, py1);
        int slot = atomic_inc(count);
        if (slot < capacity) prims[slot] = r;
    }
}

// Exact primitives: spheres (kind PRIM_SPHERE) bounded by their projected box, planes everywhere.
__kernel void raster_setup_exact(__global const View* view, __global const int2* src, int n,
                                 __global const float4* spheres, __global RasterPrim* prims) {
    int i = get_global_id(0);
    if (i >= n) return;
    int2 s = src[i];
    int W = view->size.x, H = view->size.y;
    int4 box = (int4)(0, 0, W - 1, H - 1);
    if (s.x == PRIM_SPHERE) {
        float4 sp = spheres[s.y];
        float xmin = INFINITY, ymin = INFINITY, xmax = -INFINITY, ymax = -INFINITY;
        bool behind = false;
        for (int k = 0; k < 8; ++k) {  // the corners of its bounding cube
            float4 p = (float4)(sp.x + ((k & 1) ? sp.w : -sp.w), sp.y + ((k & 2) ? sp.w : -sp.w),
                                sp.z + ((k & 4) ? sp.w : -sp.w), 1.0f);
            float w = dot(view->m[3], p);
            float v = view->size.z ? dot(view->m[2], p) : w;
            if (!(v > view->params.x) || !(w > 0.0f)) behind = true;
            float x = dot(view->m[0], p) / w, y = dot(view->m[1], p) / w;
            xmin = fmin(xmin, x);
            xmax = fmax(xmax, x);
            ymin = fmin(ymin, y);
            ymax = fmax(ymax, y);
        }
        if (!behind) {  // a cube corner behind the eye: keep the whole screen
            box = (int4)(max((int)floor(xmin) - 1, 0), max((int)floor(ymin) - 1, 0), min((int)floor(xmax) + 1, W - 1),
                         min((int)floor(ymax) + 1, H - 1));
        }
    }
    RasterPrim r;
    r.v01 = (int4)(0);
    r.v2k = (int4)(0, 0, s.x, s.y);
    r.iw = (float4)(0.0f, 0.0f, 0.0f, 1.0f);  // w = 1: exact
    r.vd = r.b1 = r.b2 = (float4)(0.0f);
    r.bbox = box;
    prims[i] = r;
}

// ---------------------------------------------------------------------------- binning

// Whether triangle r can cover any sample of the tile with pixel corner (tx, ty): the edge
// function of each edge at the tile corner farthest inside must not be negative.
bool triangle_touches_tile(const RasterPrim* r, int tx, int ty) {
    long x[3] = {r->v01.x, r->v01.z, r->v2k.x}, y[3] = {r->v01.y, r->v01.w, r->v2k.y};
    long lo_x = (long)tx * (long)RASTER_SUBPIXEL, lo_y = (long)ty * (long)RASTER_SUBPIXEL;
    long hi_x = lo_x + (long)(RASTER_TILE * RASTER_SUBPIXEL), hi_y = lo_y + (long)(RASTER_TILE * RASTER_SUBPIXEL);
    for (int e = 0; e < 3; ++e) {
        int f = (e + 1) % 3;
        long dx = x[f] - x[e], dy = y[f] - y[e];
        // edge_fn grows with py when dx > 0 and falls with px when dy > 0
        long px = dy > 0 ? lo_x : hi_x, py = dx > 0 ? hi_y : lo_y;
        if (edge_fn(x[e], y[e], x[f], y[f], px, py) < 0) return false;
    }
    return true;
}

// fill = 0: counts each tile's primitives into tile_count; fill = 1: writes their indices into
// lists at the cursors (initialised to each tile's first slot).
__kernel void raster_bin(__global const View* view, __global const RasterPrim* prims, int n,
                         __global int* tile_count, __global int* lists, int fill) {
    int i = get_global_id(0);
    if (i >= n) return;
    RasterPrim r = prims[i];
    int tiles_x = view->size.w;
    bool exact = r.iw.w != 0.0f;
    for (int ty = r.bbox.y / RASTER_TILE; ty <= r.bbox.w / RASTER_TILE; ++ty) {
        for (int tx = r.bbox.x / RASTER_TILE; tx <= r.bbox.z / RASTER_TILE; ++tx) {
            if (!exact && !triangle_touches_tile(&r, tx * RASTER_TILE, ty * RASTER_TILE)) continue;
            int t = ty * tiles_x + tx;
            int slot = atomic_inc(&tile_count[t]);
            if (fill) lists[slot] = i;
        }
    }
}

// ---------------------------------------------------------------------------- tiles

// Nearest primitive per pixel. The sample position of each pixel is pixel_sample (kernels/film.cl)
// of (index, seed, sampler), so the shading pass can rebuild the same camera ray. Outputs:
// gbuf (kind, index, b1, b2 bits) and depth (view depth, +inf where nothing is seen), at
// depth[depth_offset + pixel]. Ties in depth go to the primitive of lower (kind, index).
__kernel __attribute__((reqd_work_group_size(RASTER_TILE, RASTER_TILE, 1))) void raster_tiles(
    __global const View* view, __global const RasterPrim* prims, __global const int* tile_first,
    __global const int* lists, __global const float4* spheres, __global const float4* planes,
    uint index, uint seed, int sampler, uint spp_total, int affine, int write_gbuf,
    __global int4* gbuf, __global float* depth, int depth_offset) {
    __local RasterPrim batch[RASTER_TILE * RASTER_TILE];
    int W = view->size.x, H = view->size.y;
    int x = get_global_id(0), y = get_global_id(1);
    int lid = get_local_id(1) * RASTER_TILE + get_local_id(0);
    int tile = get_group_id(1) * view->size.w + get_group_id(0);
    bool active = x < W && y < H;
    int pixel = y * W + x;
    float2 j = active ? pixel_sample(pixel, index, seed, sampler, spp_total) : (float2)(0.5f);
    float sx = (float)x + j.x, sy = (float)y + j.y;
    long px = (long)rint(sx * RASTER_SUBPIXEL), py = (long)rint(sy * RASTER_SUBPIXEL);
    Ray ray = view_ray(view, sx, sy);
    float near = view->params.x;
    float best = INFINITY;
    int4 g = (int4)(PRIM_NONE, -1, 0, 0);
    int first = tile_first[tile], count = tile_first[tile + 1] - first;
    for (int base = 0; base < count; base += RASTER_TILE * RASTER_TILE) {
        barrier(CLK_LOCAL_MEM_FENCE);
        if (base + lid < count) batch[lid] = prims[lists[first + base + lid]];
        barrier(CLK_LOCAL_MEM_FENCE);
        int m = min(count - base, RASTER_TILE * RASTER_TILE);
        for (int k = 0; active && k < m; ++k) {
            __local const RasterPrim* r = &batch[k];
            if (x < r->bbox.x || x > r->bbox.z || y < r->bbox.y || y > r->bbox.w) continue;  // cheap reject
            int kind = r->v2k.z, id = r->v2k.w;
            float v, b1 = 0.0f, b2 = 0.0f;
            if (r->iw.w != 0.0f) {  // exact primitive: the ray tracers' own intersection
                float t;
                bool hit = kind == PRIM_SPHERE ? intersect_sphere(ray.o, ray.d, INFINITY, spheres[id], &t)
                                               : intersect_bounded_plane(ray.o, ray.d, INFINITY, planes[2 * id],
                                                                         planes[2 * id + 1], &t);
                if (!hit) continue;
                v = view_depth(view, ray.o + t * ray.d);
                if (!(v >= near)) continue;
                b1 = t;
            } else {
                long x0 = r->v01.x, y0 = r->v01.y, x1 = r->v01.z, y1 = r->v01.w, x2 = r->v2k.x, y2 = r->v2k.y;
                long e0 = edge_fn(x1, y1, x2, y2, px, py);  // weight of vertex 0
                long e1 = edge_fn(x2, y2, x0, y0, px, py);  // vertex 1
                long e2 = edge_fn(x0, y0, x1, y1, px, py);  // vertex 2
                // Top-left rule: on an edge, inside only for top edges (horizontal, going right in
                // this winding) and left edges (going up).
                bool tl0 = (y2 == y1 && x2 > x1) || y2 < y1;
                bool tl1 = (y0 == y2 && x0 > x2) || y0 < y2;
                bool tl2 = (y1 == y0 && x1 > x0) || y1 < y0;
                if (e0 < 0 || e1 < 0 || e2 < 0 || (e0 == 0 && !tl0) || (e1 == 0 && !tl1) || (e2 == 0 && !tl2)) continue;
                float area = (float)(e0 + e1 + e2);
                float l0 = (float)e0 / area, l1 = (float)e1 / area, l2 = (float)e2 / area;
                // Hyperbolic weights mu_i = l_i (1/w_i) / sum l_j (1/w_j) (slide 61).
                float q0 = l0 * r->iw.x, q1 = l1 * r->iw.y, q2 = l2 * r->iw.z;
                float qs = q0 + q1 + q2;
                float m0 = q0 / qs, m1 = q1 / qs, m2 = q2 / qs;
                v = m0 * r->vd.x + m1 * r->vd.y + m2 * r->vd.z;  // exact for either projection
                if (affine) {
                    m0 = l0;
                    m1 = l1;
                    m2 = l2;
                }
                b1 = m0 * r->b1.x + m1 * r->b1.y + m2 * r->b1.z;
                b2 = m0 * r->b2.x + m1 * r->b2.y + m2 * r->b2.z;
            }
            bool closer = v < best || (v == best && (kind < g.x || (kind == g.x && id < g.y)));
            if (!closer) continue;
            best = v;
            g = (int4)(kind, id, as_int(b1), as_int(b2));
        }
    }
    if (!active) return;
    depth[depth_offset + pixel] = best;
    if (write_gbuf) gbuf[pixel] = g;
}

// The hit a G-buffer entry describes for ray r of its pixel: triangles by their barycentrics,
// planes (and spheres when exact_spheres) by the distance along r stored in b1, tessellated
// spheres by the view depth v (surface_at then projects the facet's point onto the sphere).
inline Hit gbuffer_hit(__global const View* view, int4 g, float v, const Ray* r, bool exact_spheres) {
    Hit h;
    h.kind = g.x;
    h.index = g.y;
    h.b1 = as_float(g.z);
    h.b2 = as_float(g.w);
    h.t = h.b1;
    if (h.kind == PRIM_TRIANGLE || (h.kind == PRIM_SPHERE && !exact_spheres)) {
        float v0 = view_depth(view, r->o);
        h.t = (v - v0) / (view_depth(view, r->o + r->d) - v0);  // view depth is affine along the ray
    }
    return h;
}
