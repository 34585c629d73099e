// Nested media for the Whitted and distributed ray tracers: every pending ray carries the
// transmitting materials it is inside, so a surface refracts by the ratio of the indices on its
// two sides (glass in water: 1.5 / 1.33) while each material states one absolute index.
// Mitsuba's dielectrics keep their own int_ior / ext_ior at their interface, as in Mitsuba.
// requires: types.cl numerics.cl scene.cl bvh.cl

// Media tracked per ray. Entering a fifth is not recorded (and counted, COUNTER_MEDIUM_OVERFLOW):
// inside it the ray still refracts correctly at its surface (leaving an unrecorded medium goes
// into the innermost recorded one), only surfaces nested deeper see the fourth as outside.
#define MEDIA_DEPTH 4  // also the width of media_record's int4
// Surfaces the probe of media_around crosses at most: every loop gets a hard cap; a probe that
// has not left the scene by then keeps the enclosing media found so far (the innermost).
#define MEDIA_PROBE_SURFACES 32

typedef struct {
    int mat[MEDIA_DEPTH];  // materials entered, outermost first
    int n;
} Media;

// In no medium but the air around everything (unused slots -1, as media_record writes them).
inline Media media_none(void) {
    Media md;
    md.n = 0;
    for (int i = 0; i < MEDIA_DEPTH; ++i) md.mat[i] = -1;
    return md;
}

// Position of the innermost entry m in list[0 .. n), or -1: leaving m ends its latest entry.
inline int find_last(const int* list, int n, int m) {
    for (int i = n - 1; i >= 0; --i)
        if (list[i] == m) return i;
    return -1;
}

// Removes list[k], keeping the order of the others (which medium is innermost matters).
inline void remove_at(int* list, int* n, int k) {
    for (int i = k; i < *n - 1; ++i) list[i] = list[i + 1];
    *n -= 1;
}

// Index inside material m, absolute: the stack compares materials through it.
inline float medium_ior(const Scene* s, int m) { return s->materials[m].kt.w; }

// Index of the medium a ray is in: the innermost entered, or 1 (the air around everything).
inline float media_ior(const Scene* s, const Media* md) { return md->n > 0 ? medium_ior(s, md->mat[md->n - 1]) : 1.0f; }

// Crossing material m's surface, entering it or leaving it: returns the indices on the near and
// far side (x, y) and turns *md into the media beyond; *dropped = 1 where a fifth medium could
// not be recorded. Leaving a medium the stack does not hold (the ray started in it unseen, or it
// was a dropped fifth) goes from m into the innermost recorded medium; leaving one entered before
// the innermost (overlapping objects) keeps the ray in the innermost: no bending.
float2 media_cross(const Scene* s, Media* md, int m, bool entering, int* dropped) {
    float near = media_ior(s, md);
    *dropped = 0;
    if (entering) {
        if (md->n < MEDIA_DEPTH)
            md->mat[md->n++] = m;
        else
            *dropped = 1;
        return (float2)(near, medium_ior(s, m));
    }
    int k = find_last(md->mat, md->n, m);
    if (k < 0) return (float2)(medium_ior(s, m), near);
    remove_at(md->mat, &md->n, k);
    return (float2)(near, media_ior(s, md));
}

// The indices on the near and far side of the surface hit, with *md updated as media_cross does.
// A Mitsuba dielectric's interface is its own int_ior / ext_ior whatever the stack says (so a
// lone glass with ext_ior = 1.33 behaves as in Mitsuba); its inside still counts as a medium.
float2 interface_iors(const Scene* s, const SurfaceHit* sh, Media* md, int* dropped) {
    float2 n = media_cross(s, md, sh->material, sh->front, dropped);
    __global const Material* m = &s->materials[sh->material];
    if (material_flags(m) & MAT_RELATIVE_IOR) {
        float ior = m->ks_ior.w;
        n = sh->front ? (float2)(1.0f, ior) : (float2)(ior, 1.0f);
    }
    return n;
}

// The media enclosing point o (the camera's eye): a ray from o crosses every surface on its way
// out, and each transmitting surface it leaves without having entered it (along this ray)
// encloses o, innermost first. Topology only: the ray goes straight through everything, opaque
// or not, up to MEDIA_PROBE_SURFACES surfaces; closed surfaces are assumed. Its direction is
// skewed to every axis so it does not run along the faces of axis-aligned boxes.
Media media_around(const Scene* s, float3 o, float time, int* rays) {
    int entered[MEDIA_PROBE_SURFACES];
    int n_entered = 0;
    int enclosing[MEDIA_DEPTH];
    int n_enclosing = 0;
    Ray r;
    r.o = o;
    r.d = normalize((float3)(0.3183099f, 0.5772157f, 0.7519885f));
    r.tmax = INFINITY;
    r.time = time;
    for (int k = 0; k < MEDIA_PROBE_SURFACES; ++k) {
        Hit h;
        *rays += 1;
        if (!intersect_scene(s, &r, &h)) break;
        SurfaceHit sh = surface_at(s, &r, &h);
        int m = sh.material;
        if (material_transmits(s, m)) {
            int j = sh.front ? -1 : find_last(entered, n_entered, m);
            if (sh.front)
                entered[n_entered++] = m;  // at most one per surface crossed: always room
            else if (j >= 0)
                remove_at(entered, &n_entered, j);
            else if (n_enclosing < MEDIA_DEPTH)  // more enclosing media: the innermost four
                enclosing[n_enclosing++] = m;
        }
        float3 d = r.d;
        r = spawn_ray(&sh, d);
    }
    Media md = media_none();
    md.n = n_enclosing;
    for (int i = 0; i < n_enclosing; ++i) md.mat[i] = enclosing[n_enclosing - 1 - i];
    return md;
}

// Media as the int4 a buffer row carries (unused slots -1), and back.
inline int4 media_record(const Media* md) {
    return (int4)(md->n > 0 ? md->mat[0] : -1, md->n > 1 ? md->mat[1] : -1, md->n > 2 ? md->mat[2] : -1,
                  md->n > 3 ? md->mat[3] : -1);
}
inline Media media_from_record(int4 rec) {
    Media md = media_none();
    int m[4] = {rec.x, rec.y, rec.z, rec.w};
    for (int i = 0; i < 4 && m[i] >= 0; ++i) md.mat[md.n++] = m[i];
    return md;
}
