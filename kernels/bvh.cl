// BVH traversal with a fixed-size stack (OpenCL has no recursion): closest hit for camera and
// secondary rays, and the transmittance of a shadow segment (product of the transmission
// colours of everything it crosses, zero at the first opaque surface).
// requires: types.cl numerics.cl intersect.cl scene.cl

#define BVH_STACK 64  // the builder guarantees depth < 64
#define TRACE_CLOSEST 0
#define TRACE_TRANSMIT 1

// Multiplies *transmit by the material's transmission colour once per surface crossing.
inline bool attenuate(const Scene* s, int material, int crossings, float3* transmit) {
    float3 kt = s->materials[material].kt.xyz;
    for (int i = 0; i < crossings; ++i) *transmit *= kt;
    return max3(*transmit) > 0.0f;
}

// Tests one BVH primitive; in closest mode it shortens ray->tmax and fills *hit.
// In transmit mode it returns false once the segment is fully blocked.
inline bool visit_primitive(const Scene* s, int ref, Ray* ray, const RayShear* shear, int mode,
                            Hit* hit, float3* transmit) {
#ifdef HAS_TRIANGLES
    if (ref >= 0) {
        float3 p0, p1, p2;
        triangle_vertices(s, ref, ray->time, &p0, &p1, &p2);
        float t, b1, b2;
        if (intersect_triangle(ray->o, ray->tmax, shear, p0, p1, p2, &t, &b1, &b2)) {
            if (mode == TRACE_TRANSMIT) return attenuate(s, s->tri_mat[ref], 1, transmit);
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
        float4 sp = sphere_at(s, i, ray->time);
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
            ray->tmax = t;
            hit->t = t;
            hit->kind = PRIM_SPHERE;
            hit->index = i;
        }
    }
#endif
    return true;
}

// Walks planes and the BVH. Closest mode: returns whether anything was hit (hit filled, ray->tmax
// shortened). Transmit mode: returns whether any light gets through (*transmit holds how much).
bool trace(const Scene* s, Ray* ray, int mode, Hit* hit, float3* transmit) {
    hit->kind = PRIM_NONE;
#ifdef HAS_PLANES
    for (int i = 0; i < s->num_planes; ++i) {
        float t;
        if (intersect_plane(ray->o, ray->d, ray->tmax, s->planes[i], &t)) {
            if (mode == TRACE_TRANSMIT) {
                if (!attenuate(s, s->plane_mat[i], 1, transmit)) return false;
            } else {
                ray->tmax = t;
                hit->t = t;
                hit->kind = PRIM_PLANE;
                hit->index = i;
            }
        }
    }
#endif
#if defined(HAS_TRIANGLES) || defined(HAS_SPHERES)
    RayShear shear = ray_shear(ray->d);
    float3 inv_d = 1.0f / ray->d;
    int stack_node[BVH_STACK];
    float stack_t[BVH_STACK];  // entry distance: skipped once a closer hit is known
    int top = 0;
    int node = 0;
    for (;;) {
        // A record holds both children: (lo, ref), (hi, count) each; see pack_bvh().
        float4 lo_a = s->bvh_nodes[4 * node], hi_a = s->bvh_nodes[4 * node + 1];
        float4 lo_b = s->bvh_nodes[4 * node + 2], hi_b = s->bvh_nodes[4 * node + 3];
        int count_a = as_int(hi_a.w), count_b = as_int(hi_b.w);
        float ta, tb;
        bool hit_a = count_a >= 0 && intersect_box(ray->o, inv_d, ray->tmax, lo_a.xyz, hi_a.xyz, &ta);
        bool hit_b = count_b >= 0 && intersect_box(ray->o, inv_d, ray->tmax, lo_b.xyz, hi_b.xyz, &tb);
        if (hit_a && count_a > 0) {
            int first = as_int(lo_a.w);
            for (int k = first; k < first + count_a; ++k)
                if (!visit_primitive(s, s->prim_refs[k], ray, &shear, mode, hit, transmit)) return false;
            hit_a = false;
        }
        if (hit_b && count_b > 0) {
            int first = as_int(lo_b.w);
            for (int k = first; k < first + count_b; ++k)
                if (!visit_primitive(s, s->prim_refs[k], ray, &shear, mode, hit, transmit)) return false;
            hit_b = false;
        }
        if (hit_a && hit_b) {  // visit the nearer child first, keep the other for later
            bool a_first = ta <= tb;
            stack_node[top] = a_first ? as_int(lo_b.w) : as_int(lo_a.w);
            stack_t[top++] = a_first ? tb : ta;
            node = a_first ? as_int(lo_a.w) : as_int(lo_b.w);
            continue;
        }
        if (hit_a || hit_b) {
            node = hit_a ? as_int(lo_a.w) : as_int(lo_b.w);
            continue;
        }
        for (;;) {
            if (top == 0) return mode == TRACE_TRANSMIT ? max3(*transmit) > 0.0f : hit->kind != PRIM_NONE;
            --top;
            // Entry distances carry rounding: skip only when the node is surely beyond the hit.
            if (stack_t[top] <= ray->tmax * (1.0f + 2.0f * gamma_n(3))) break;
        }
        node = stack_node[top];
    }
#endif
    return mode == TRACE_TRANSMIT ? max3(*transmit) > 0.0f : hit->kind != PRIM_NONE;
}

// Closest hit along the ray.
inline bool intersect_scene(const Scene* s, Ray* ray, Hit* hit) {
    float3 unused = (float3)(1.0f);
    return trace(s, ray, TRACE_CLOSEST, hit, &unused);
}

// Fraction of light passing along the segment: 0 if anything opaque lies on it, otherwise the
// product of the transmission colours crossed (coloured shadows, slides 19-20 of the notes).
inline float3 transmittance(const Scene* s, Ray ray) {
    Hit unused;
    float3 transmit = (float3)(1.0f);
    return trace(s, &ray, TRACE_TRANSMIT, &unused, &transmit) ? transmit : (float3)(0.0f);
}
