"""A Scene flattened into device buffers, with the ``-D`` defines its kernels need.

The buffer order here must match ``SCENE_PARAMS`` in ``kernels/scene.cl``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pyopencl as cl

from . import microfacet
from .bvh import BVH, build_bvh, overlap_pairs
from .device import Device, checked_buffer
from .scene import Light, Material, Scene
from .textures import MapArrays, pack_maps

LIGHT_KIND = {"point": 0, "spot": 0, "directional": 1}
LIGHT_AREA_TRIANGLES, LIGHT_AREA_SPHERE = 2, 3
MAT_FRESNEL, MAT_TWO_SIDED, MAT_RELATIVE_IOR, MAT_PLASTIC, MAT_NONLINEAR = 1, 2, 4, 8, 16  # kernels/types.cl
MAT_CONDUCTOR, MAT_BECKMANN, MAT_THIN, MAT_MASK, MAT_BLEND, MAT_LAMBERT = 32, 64, 128, 256, 512, 1024
MAT_SPECULAR, MAT_GLOSSY = 2048, 4096
# From this many triangles and spheres on, packets hand subtrees that one ray alone enters to
# bvh.cl's single-ray walk (kernels/packet.cl). Measured, path tracer at 8 lanes, AMD EPYC AVX2
# (interleaved, same images): 100k-triangle mesh 1.12x and 62k (Mitsuba's matpreview) 1.05x
# faster; 400 triangles even; the 36-triangle Cornell box 1.24x slower (each walk's set-up
# outweighs the few nodes it visits).
SINGLE_RAY_PRIMITIVES = 4096
MATERIAL_ROWS = 8  # float4 rows of a Material
PLASTIC_TABLE_ROWS = microfacet.TABLE_SIZE // 4 // MATERIAL_ROWS  # a rough plastic's T table, after the materials
PRIM_TRIANGLE, PRIM_SPHERE, PRIM_PLANE = 1, 2, 3  # kernels/types.cl
LOCAL_SIZE = 64  # work-group size, pinned: PoCL compiles a kernel again for every new local size


def launch_items(queue: cl.CommandQueue, kernel: cl.Kernel, n: int, *args) -> None:
    """Launch ``kernel`` over n work-items (rounded up to whole groups of LOCAL_SIZE; kernels
    check their bounds), with ``args`` if given."""
    if args:
        kernel.set_args(*args)
    size = max(-(-int(n) // LOCAL_SIZE), 1) * LOCAL_SIZE
    cl.enqueue_nd_range_kernel(queue, kernel, (size,), (LOCAL_SIZE,))


BVH_STACK = {4: 96, 8: 224}  # BVH_STACK in kernels/bvh.cl, by node width


def pack_bvh(bvh: BVH, width: int = 4) -> np.ndarray:
    """Device layout of kernels/bvh.cl: a ``width``-wide BVH (4 or 8, BVH_WIDTH) collapsed from
    the binary one, one record of 8 rows of ``width`` floats per node holding its children in
    SoA form, so the kernel tests all their boxes with one vector operation per step. Record
    rows: lo.x, hi.x, lo.y, hi.y, lo.z, hi.z (one lane per child), ref, count (int bits). Per
    child: count > 0 a leaf whose primitives start at prim_refs[ref], count == 0 an inner child
    at record ref, count < 0 an empty slot with an inverted box (+inf, -inf) that no ray enters.
    Records are numbered breadth first, root 0; returned as float4 rows.

    Each record takes a binary inner node's two children and replaces each inner one by its two
    children (so every record spans two binary levels, which bounds the depth and the device
    stack), then, while a slot is free, opens the inner child of largest surface area."""
    if width not in BVH_STACK:
        raise ValueError(f"BVH width {width}: 4 or 8")

    def empty_records(n: int) -> np.ndarray:  # n records whose slots are all empty
        rec = np.zeros((n, 8, width), np.float32)
        rec[:, 0:6:2] = np.inf
        rec[:, 1:6:2] = -np.inf
        rec[:, 7] = np.int32(-1).view(np.float32)
        return rec

    lo, hi = bvh.node_lo.astype(np.float32), bvh.node_hi.astype(np.float32)
    first, count = bvh.node_first.astype(np.int64), bvh.node_count.astype(np.int64)
    if len(count) == 1 or count[0] > 0:  # the whole tree is one leaf (or empty): one record
        rec = empty_records(1)
        rec[0, 0:6:2, 0], rec[0, 1:6:2, 0] = lo[0], hi[0]
        rec[0, 6, 0] = np.int32(0).view(np.float32)
        rec[0, 7, 0] = np.int32(count[0] if count[0] > 0 else -1).view(np.float32)
        return rec.reshape(-1, 4)
    ext = hi - lo
    area = ext[:, 0] * ext[:, 1] + ext[:, 1] * ext[:, 2] + ext[:, 2] * ext[:, 0]
    inner = count == 0
    levels = []
    frontier = np.zeros(1, np.int64)  # binary inner nodes that become records, this level
    n_records = 0
    depth = 0
    while frontier.size:
        f = frontier.size
        slots = np.full((f, width), -1, np.int64)
        slots[:, 0], slots[:, 1] = first[frontier], first[frontier] + 1
        used = np.full(f, 2, np.int64)
        for j in (0, 1):  # both children opened where inner: two binary levels per record
            rows = np.flatnonzero(inner[slots[:, j]])
            opened = slots[rows, j]
            slots[rows, j] = first[opened]
            slots[rows, used[rows]] = first[opened] + 1
            used[rows] += 1
        for _ in range(width - 2):  # then the largest inner child, while a slot is free
            cand = np.where(slots >= 0, slots, 0)
            score = np.where((slots >= 0) & inner[cand], area[cand], -np.inf)
            j = np.argmax(score, axis=1)
            rows = np.flatnonzero((used < width) & np.isfinite(score[np.arange(f), j]))
            if not rows.size:
                break
            opened = slots[rows, j[rows]]
            slots[rows, j[rows]] = first[opened]
            slots[rows, used[rows]] = first[opened] + 1
            used[rows] += 1
        valid = slots >= 0
        cand = np.where(valid, slots, 0)
        is_inner = valid & inner[cand]
        child_record = np.full((f, width), -1, np.int64)
        child_record[is_inner] = n_records + f + np.arange(int(is_inner.sum()))
        levels.append((slots, valid, is_inner, child_record))
        n_records += f
        frontier = slots[is_inner]
        depth += 1
    if (width - 1) * (depth + 1) > BVH_STACK[width]:
        raise ValueError(f"BVH too deep for the device stack: {width}-wide depth {depth}")
    rec = empty_records(n_records)
    start = 0
    for slots, valid, is_inner, child_record in levels:
        f = len(slots)
        r = rec[start : start + f]
        cand = np.where(valid, slots, 0)
        for axis in range(3):
            r[:, 2 * axis] = np.where(valid, lo[cand, axis], np.inf)
            r[:, 2 * axis + 1] = np.where(valid, hi[cand, axis], -np.inf)
        ref = np.where(is_inner, child_record, np.where(valid, first[cand], 0)).astype(np.int32)
        cnt = np.where(valid, count[cand], -1).astype(np.int32)
        r[:, 6] = ref.view(np.float32)
        r[:, 7] = cnt.view(np.float32)
        start += f
    return rec.reshape(-1, 4)


def _outward(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float64 boxes rounded outward to float32, so they stay conservative."""
    lo32 = lo.astype(np.float32)
    hi32 = hi.astype(np.float32)
    lo32 = np.where(lo32 > lo, np.nextafter(lo32, np.float32(-np.inf)), lo32)
    hi32 = np.where(hi32 < hi, np.nextafter(hi32, np.float32(np.inf)), hi32)
    return lo32, hi32


@dataclass
class SceneArrays:
    """Host-side arrays of the device scene (also what kernel tests feed to the device)."""

    tri_pos: np.ndarray  # (T,3,3) float32
    tri_mat: np.ndarray  # (T,) int32
    tri_nrm: np.ndarray | None  # (T,3,4) float32: corner normals, w of corner 0 = 1 where a triangle has them
    spheres: np.ndarray  # (S,4) float32
    sphere_mat: np.ndarray
    planes: np.ndarray  # (P,4) float32: unit normal n, offset w (dot(n, x) = w)
    plane_mat: np.ndarray
    materials: np.ndarray  # (M,6,4) float32
    lights: np.ndarray  # (max(L,1),3,4) float32: point and directional lights, then area lights
    num_lights: int
    light_tris: np.ndarray  # (E,) int32 emissive triangles, grouped per area light
    light_cdf: np.ndarray  # (E,) float32 per-light cumulative area fraction (last of a light = 1)
    tri_light: np.ndarray  # (T,) int32 area light of each triangle, -1 if none
    sphere_light: np.ndarray  # (S,) int32 area light of each sphere, -1 if none
    bvh: BVH
    prim_refs: np.ndarray  # (N,) int32: >= 0 triangle, < 0 sphere ~ref
    build_seconds: float
    motions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 4), np.float32))  # (K,3,4)
    tri_motion: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  # (T,) or -1
    sphere_motion: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  # (S,) or -1
    maps: MapArrays | None = None  # textures, uvs, uv mappings, environment map (see scene_maps)
    # (T,4) float32 dp/du of each triangle (Mitsuba's: from its uvs, else its first edge), for
    # anisotropic microfacets; None when no material is anisotropic
    tri_tangent: np.ndarray | None = None
    # where a hit on glass asks prefer_coincident_opaque (kernels/bvh.cl), coincident_candidates:
    # (T,) int32 1 for a transmitting triangle near an opaque surface; (S,2,4) float32 the box
    # a sphere's hit must lie in
    tri_coincident: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    sphere_contact: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 4), np.float32))
    # (P,4) float32 each plane's bound: centre, radius^2 (+inf: unbounded); a bounded plane is a
    # disk. On the device the planes buffer holds (n, w) and this row in turn (plane_rows).
    plane_disk: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))

    @property
    def has_motion(self) -> bool:
        return len(self.motions) > 0

    @property
    def has_area_lights(self) -> bool:
        return bool(len(self.light_tris)) or bool((self.sphere_light >= 0).any())


def _light_record(light: Light) -> list[list[float]]:
    """Point and directional lights; a spot is a point light with a cone (kernels/lights.cl)."""
    axis, cutoff, beam = [0.0, 0.0, 1.0], np.pi, np.pi
    if light.cone is not None:
        axis, cutoff, beam = [*light.cone[0]], light.cone[1], light.cone[2]
    return [[*light.vector, LIGHT_KIND[light.kind]], [*light.power, beam], [*axis, cutoff]]


def _lights(scene: Scene, tri_pos: np.ndarray, tri_mat: np.ndarray, sphere_mat: np.ndarray):
    """Point and directional lights first, then one area light per emissive shape."""
    records = [_light_record(light) for light in scene.lights]
    as_f = lambda v: np.int32(v).view(np.float32)  # noqa: E731
    tri_light = np.full(len(tri_pos), -1, np.int32)
    light_tris, light_cdf = [], []
    first_tri = emissive = 0
    for mesh in scene.meshes:
        count = len(mesh.positions)
        material = scene.materials[mesh.material]
        if material.is_emitter:
            idx = np.arange(first_tri, first_tri + count)
            p = mesh.positions
            area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
            total = area.sum()
            cdf = np.cumsum(area) / total
            cdf[-1] = 1.0
            tri_light[idx] = len(records)
            records.append(
                [
                    [0, 0, 0, LIGHT_AREA_TRIANGLES],
                    [0, 0, 0, 0],
                    [as_f(emissive), as_f(count), total, as_f(mesh.material)],
                ]
            )
            light_tris.append(idx)
            light_cdf.append(cdf)
            emissive += count
        first_tri += count
    sphere_light = np.full(len(scene.spheres), -1, np.int32)
    for i, sphere in enumerate(scene.spheres):
        if scene.materials[sphere.material].is_emitter:
            sphere_light[i] = len(records)
            area = 4 * np.pi * sphere.radius**2
            records.append(
                [[0, 0, 0, LIGHT_AREA_SPHERE], [0, 0, 0, 0], [as_f(i), as_f(1), area, as_f(sphere.material)]]
            )
    lights = np.array(records, np.float32).reshape(-1, 3, 4) if records else np.zeros((1, 3, 4), np.float32)
    cat = lambda parts, dt: np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)  # noqa: E731
    return lights, len(records), cat(light_tris, np.int32), cat(light_cdf, np.float32), tri_light, sphere_light


def _motions(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Motion records of kernels/scene.cl and the motion index of every triangle and sphere."""
    records = []
    tri_motion = np.full(scene.triangle_count, -1, np.int32)
    first = 0
    for mesh in scene.meshes:
        if mesh.motion is not None:
            tri_motion[first : first + len(mesh.positions)] = len(records)
            records.append(mesh.motion)
        first += len(mesh.positions)
    sphere_motion = np.full(len(scene.spheres), -1, np.int32)
    for i, sphere in enumerate(scene.spheres):
        if sphere.motion is not None:
            sphere_motion[i] = len(records)
            records.append(sphere.motion)
    motions = np.zeros((len(records), 3, 4), np.float32)
    for i, m in enumerate(records):
        motions[i] = [[*m.pivot, m.angle], [*m.axis, 0], [*m.translate, 0]]
    return motions, tri_motion, sphere_motion


MOTION_STEPS = 16


def _swept_boxes(scene: Scene, points: np.ndarray, motion_ids: np.ndarray, radius) -> tuple[np.ndarray, np.ndarray]:
    """Boxes holding points (N,K,3) (plus radius) over the whole shutter interval: the union over
    MOTION_STEPS + 1 instants, padded by how far a rotating point's arc bulges past its chords."""
    records = [m.motion for m in scene.meshes if m.motion is not None] + [
        s.motion for s in scene.spheres if s.motion is not None
    ]
    pts = points.astype(np.float64)
    lo = np.full((len(pts), 3), np.inf)
    hi = np.full((len(pts), 3), -np.inf)
    for mid in np.unique(motion_ids):
        sel = motion_ids == mid
        m = records[mid]
        p = pts[sel].reshape(-1, 3)
        for t in np.linspace(0.0, 1.0, MOTION_STEPS + 1):
            q = m.at(p, t).reshape(int(sel.sum()), -1, 3)
            lo[sel] = np.minimum(lo[sel], q.min(axis=1))
            hi[sel] = np.maximum(hi[sel], q.max(axis=1))
        # A chord of an arc of angle a at distance d from the axis misses it by d (1 - cos(a/2)).
        dist = np.linalg.norm(p - m.pivot, axis=1).reshape(int(sel.sum()), -1).max(axis=1)
        bulge = dist * (1 - np.cos(abs(m.angle) / MOTION_STEPS / 2))
        lo[sel] -= bulge[:, None]
        hi[sel] += bulge[:, None]
    r = np.broadcast_to(np.asarray(radius, np.float64).reshape(-1, 1) if np.ndim(radius) else radius, lo.shape)
    return _outward(lo - r, hi + r)


def corner_bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-primitive box of points (N, K, 3): the corners' elementwise min and max, K - 1
    np.minimum / np.maximum calls over whole columns (numpy's reduction over the middle axis took
    7x as long: 0.096 against 0.014 s for 1M triangles, AMD EPYC Zen 5). Exact, NaN kept as min
    and max keep it."""
    lo, hi = points[:, 0], points[:, 0]
    for k in range(1, points.shape[1]):
        lo, hi = np.minimum(lo, points[:, k]), np.maximum(hi, points[:, k])
    return lo, hi


def row_max(a: np.ndarray) -> np.ndarray:
    """The largest of each row of a (N, 3) array, column by column (as corner_bounds, for the
    same reason: 0.047 against 0.005 s for 1M rows)."""
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])


def degenerate_triangles(tri_pos: np.ndarray) -> np.ndarray:
    """(T,) mask of triangles with an exactly zero edge cross product: kernels/intersect.cl's
    triangle_degenerate, the same float64 differences and products (each correctly rounded,
    no fused operations), so both decide alike."""
    # Column by column, no stacked (T, 3) array and no reduction over its rows: 37 against 94
    # ms at 1M triangles (AMD EPYC Zen 5), the same operations on the same values.
    (ax, ay, az), (bx, by, bz) = (
        [tri_pos[:, k, a].astype(np.float64) - tri_pos[:, 0, a] for a in range(3)] for k in (1, 2)
    )
    with np.errstate(invalid="ignore"):  # non-finite corners: NaN, never degenerate
        return (ay * bz - az * by == 0) & (az * bx - ax * bz == 0) & (ax * by - ay * bx == 0)


def _material_flags(m: Material) -> int:
    flags = (MAT_FRESNEL if m.fresnel else 0) | (MAT_TWO_SIDED if m.two_sided else 0)
    flags |= MAT_RELATIVE_IOR if m.int_ior is not None else 0
    flags |= (MAT_PLASTIC if m.plastic else 0) | (MAT_NONLINEAR if m.nonlinear else 0)
    flags |= (MAT_CONDUCTOR if m.eta is not None else 0) | (MAT_BECKMANN if m.beckmann else 0)
    flags |= (MAT_THIN if m.thin else 0) | (MAT_MASK if m.opacity < 1.0 else 0)
    flags |= (MAT_LAMBERT if is_lambert(m) else 0) | (MAT_SPECULAR if is_specular(m) else 0)
    return flags | (MAT_GLOSSY if is_glossy(m) else 0)


def is_lambert(m: Material) -> bool:
    """The BSDF is kd / pi and nothing else, kd constant or textured, emission constant: what
    the path tracer's vector vertex (kernels/path.cl lambert_vertices) shades."""
    textured = set(m.textures) - {"kd"}
    plain = not (m.fresnel or m.plastic or m.thin or textured or m.blend is not None or m.eta is not None)
    return plain and m.opacity >= 1.0 and not (np.any(m.kr) or np.any(m.kt) or np.any(m.ks))


def is_specular(m: Material) -> bool:
    """Delta lobes only, untextured and not emitting: a smooth dielectric (kr and kt split by
    the Fresnel term), a thin sheet (kr reflects, kt passes straight through) or a mirror of
    constant kr alone, with a conductor's Fresnel term or none: what the path tracer's vector
    vertex (kernels/path.cl specular_vertices) shades."""
    plain = not (m.plastic or m.textures or m.blend is not None)
    plain = plain and m.opacity >= 1.0 and m.roughness == 0.0 and m.alpha_v is None and not np.any(m.emission)
    if not plain:
        return False
    if m.thin:  # surface_sample's sheet: its other coefficients take no part
        return True
    mirror = bool(np.any(m.kr)) and not (np.any(m.kd) or np.any(m.ks) or np.any(m.kt))
    return (m.fresnel and m.eta is None) or (not m.fresnel and mirror)


def is_glossy(m: Material) -> bool:
    """Untextured, not emitting, and either one isotropic microfacet reflection lobe (GGX or
    Beckmann) of kr alone, with a conductor's Fresnel term or none (Mitsuba's roughconductor),
    or a plastic, smooth or rough (its coat over kd: plastic, roughplastic). What the path
    tracer's vector vertex (kernels/path.cl glossy_eval_l) shades beside the Lambertian ones."""
    plain = not (m.fresnel or m.thin or m.textures or m.blend is not None or np.any(m.ks) or np.any(m.kt))
    plain = plain and m.opacity >= 1.0 and m.alpha_v is None and not np.any(m.emission)
    mirror = not m.plastic and m.roughness > 0.0 and bool(np.any(m.kr)) and not np.any(m.kd)
    return plain and (mirror or m.plastic)


def _materials(scene: Scene) -> np.ndarray:
    """The Material rows of kernels/types.cl: the scene's, then the partners of blends, then the
    transmittance tables of rough plastics. Records reach what they need by offsets."""
    records = list(scene.materials)
    partner = {}
    for i, m in enumerate(scene.materials):
        if m.blend is not None:
            partner[i] = len(records)
            records.append(m.blend[1])
    rows = np.zeros((max(len(records), 1), MATERIAL_ROWS, 4), np.float32)
    tables = []
    as_f = lambda v: np.int32(v).view(np.float32)  # noqa: E731
    for i, m in enumerate(records):
        table_offset, extra = 0, m.opacity
        if m.plastic and m.roughness > 0:
            table, extra = microfacet.plastic_tables(m.roughness, m.ior, m.beckmann)
            table_offset = len(rows) + PLASTIC_TABLE_ROWS * len(tables) - i
            tables.append(table.reshape(PLASTIC_TABLE_ROWS, MATERIAL_ROWS, 4))
        eta = m.eta if m.eta is not None else np.zeros(3)
        k = m.k if m.k is not None else np.zeros(3)
        weight = m.blend[0] if m.blend is not None else 0.0
        flags = _material_flags(m) | (MAT_BLEND if m.blend is not None else 0)
        rows[i] = [
            [*m.kd, m.exponent],
            [*m.ks, m.ior],
            [*m.kr, m.alpha_v or 0.0],  # w: anisotropic microfacets' alpha along dp/dv (0: isotropic)
            [*m.kt, m.ior if m.int_ior is None else m.int_ior],  # w: index inside (kernels/media.cl)
            [*m.emission, 0],
            [m.roughness, as_f(flags), as_f(table_offset), extra],
            [*eta, weight],
            [*k, as_f(partner.get(i, i) - i)],
        ]
    return np.concatenate([rows, *tables]) if tables else rows


def flatten(scene: Scene) -> SceneArrays:
    """Pack the scene's primitives, materials and lights, and build the BVH."""
    if scene.meshes:
        tri_pos = np.concatenate([m.positions for m in scene.meshes]).astype(np.float32)
        tri_mat = np.concatenate([np.full(len(m.positions), m.material, np.int32) for m in scene.meshes])
    else:
        tri_pos = np.zeros((0, 3, 3), np.float32)
        tri_mat = np.zeros(0, np.int32)
    tri_nrm = None
    if any(m.normals is not None for m in scene.meshes):
        parts = []
        for m in scene.meshes:
            rows = np.zeros((len(m.positions), 3, 4))
            if m.normals is not None:  # w of the first corner flags them (else all zero: geometric)
                rows[:, :, :3] = m.normals
                rows[:, 0, 3] = 1.0
            parts.append(rows)
        tri_nrm = np.concatenate(parts).astype(np.float32)
    spheres = np.array([[*s.center, s.radius] for s in scene.spheres], np.float32).reshape(-1, 4)
    sphere_mat = np.array([s.material for s in scene.spheres], np.int32)
    planes = np.array([[*p.normal, np.dot(p.normal, p.point)] for p in scene.planes], np.float32).reshape(-1, 4)
    plane_disk = np.array([[*p.point, p.radius**2] for p in scene.planes], np.float32).reshape(-1, 4)
    plane_mat = np.array([p.material for p in scene.planes], np.int32)

    materials = _materials(scene)
    lights, num_lights, light_tris, light_cdf, tri_light, sphere_light = _lights(scene, tri_pos, tri_mat, sphere_mat)

    motions, tri_motion, sphere_motion = _motions(scene)
    start = time.perf_counter()
    lo_parts, hi_parts = [], []
    # Triangles of zero area never hit (kernels/intersect.cl): static ones stay out of the BVH.
    in_bvh = np.flatnonzero(~degenerate_triangles(tri_pos) | (tri_motion >= 0))
    if len(in_bvh):
        lo, hi = corner_bounds(tri_pos[in_bvh])
        tri_motion_in = tri_motion[in_bvh]
        moving = np.flatnonzero(tri_motion_in >= 0)
        if len(moving):
            lo[moving], hi[moving] = _swept_boxes(scene, tri_pos[in_bvh[moving]], tri_motion_in[moving], 0.0)
        lo_parts.append(lo)
        hi_parts.append(hi)
    if len(spheres):
        c = spheres[:, :3].astype(np.float64)
        r = spheres[:, 3:].astype(np.float64)
        lo, hi = _outward(c - r, c + r)
        moving = np.flatnonzero(sphere_motion >= 0)
        if len(moving):
            lo[moving], hi[moving] = _swept_boxes(scene, c[moving, None, :], sphere_motion[moving], r[moving])
        lo_parts.append(lo)
        hi_parts.append(hi)
    if lo_parts:
        bvh = build_bvh(np.concatenate(lo_parts), np.concatenate(hi_parts))
    else:
        bvh = build_bvh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32))
    order = bvh.prim_order.astype(np.int64)
    n_tri = len(in_bvh)
    is_tri = order < n_tri
    prim_refs = np.empty(len(order), np.int32)
    prim_refs[is_tri] = in_bvh[order[is_tri]]
    prim_refs[~is_tri] = ~(order[~is_tri] - n_tri)
    arrays = SceneArrays(
        tri_pos,
        tri_mat,
        tri_nrm,
        spheres,
        sphere_mat,
        planes,
        plane_mat,
        materials,
        lights,
        num_lights,
        light_tris,
        light_cdf,
        tri_light,
        sphere_light,
        bvh,
        prim_refs,
        time.perf_counter() - start,
        motions,
        tri_motion,
        sphere_motion,
        tri_tangent=_triangle_tangents(scene) if any(m.alpha_v is not None for m in _parts(scene)) else None,
        plane_disk=plane_disk,
    )
    arrays.tri_coincident, arrays.sphere_contact = coincident_candidates(arrays)
    return arrays


# Margin of coincident_candidates' boxes, relative to the largest coordinate magnitude of each
# primitive: the points, error bounds and offsets of kernels/scene.cl surface_point and
# numerics.cl offset_ray_origin stay within about 6 gamma_n(7) ~ 3e-6 of it (two offsets of
# an L1 error bound of 3 gamma_n(7), and the nudges), and the intersection tests' rounding on
# the opaque side within as little; 2^-12 ~ 2.4e-4 leaves a factor of about 80.
COINCIDENT_MARGIN = 2.0**-12


def _margined(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boxes grown by COINCIDENT_MARGIN times their largest coordinate magnitude."""
    m = COINCIDENT_MARGIN * row_max(np.maximum(np.abs(lo), np.abs(hi)))[:, None]
    return lo - m, hi + m


def coincident_candidates(arrays: SceneArrays) -> tuple[np.ndarray, np.ndarray]:
    """Where a hit on glass may have an opaque surface on it: prefer_coincident_opaque
    (kernels/bvh.cl) traces the segment a ray spawned at the hit jumps over, and finds an opaque
    surface there only if one comes within rounding of the hit. Conservative, with boxes grown by
    COINCIDENT_MARGIN (_margined):
    - (T,) int32, 1 for a transmitting triangle whose box meets an opaque primitive's or an
      opaque plane;
    - (S, 2, 4) float32, a box per sphere: the union of its box's overlaps with those of opaque
      primitives and planes, grown by its margin once more; a hit on the sphere outside it skips
      the query. Opaque spheres and lone glass ones get an empty box (lo > hi).
    Moving scenes keep the query everywhere. (A 100k-triangle glass mesh in the Cornell box traced
    1.16x faster, AMD EPYC AVX2.)"""
    transmits = arrays.materials[:, 3, :3].max(axis=1) > 0
    n_tri, n_sph = len(arrays.tri_mat), len(arrays.sphere_mat)
    glass = np.concatenate([transmits[arrays.tri_mat], transmits[arrays.sphere_mat]])
    if not glass.any():  # nothing to query (an opaque 1M-triangle mesh: 0.3 s of its load)
        nowhere = np.zeros((n_sph, 3))
        return np.zeros(n_tri, np.int32), _contact_rows(np.zeros(n_sph, bool), nowhere, nowhere)
    c, r = arrays.spheres[:, :3].astype(np.float64), arrays.spheres[:, 3:].astype(np.float64)
    tri_lo, tri_hi = corner_bounds(arrays.tri_pos)  # float32 bounds: exact in float64 (concatenate)
    lo, hi = _margined(np.concatenate([tri_lo, c - r]), np.concatenate([tri_hi, c + r]))
    if arrays.has_motion:  # everywhere: an unbounded box for every sphere
        contact_lo, contact_hi = np.full((n_sph, 3), -np.inf), np.full((n_sph, 3), np.inf)
        return glass[:n_tri].astype(np.int32), _contact_rows(glass[n_tri:], contact_lo, contact_hi)
    # The overlaps of glass boxes with opaque ones, then with opaque planes' slabs.
    contact_lo, contact_hi = np.full((len(glass), 3), np.inf), np.full((len(glass), 3), -np.inf)
    opaque, glassy = np.flatnonzero(~glass), np.flatnonzero(glass)
    if len(opaque) and len(glassy):
        q, k = overlap_pairs(build_bvh(lo[opaque], hi[opaque]), lo[opaque], hi[opaque], lo[glassy], hi[glassy])
        q, k = glassy[q], opaque[k]
        for axis in range(3):
            np.minimum.at(contact_lo[:, axis], q, np.maximum(lo[q, axis], lo[k, axis]))
            np.maximum.at(contact_hi[:, axis], q, np.minimum(hi[q, axis], hi[k, axis]))
    planes = arrays.planes[~transmits[arrays.plane_mat]].astype(np.float64) if len(arrays.planes) else arrays.planes
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    for n, w in zip(planes[:, :3], planes[:, 3], strict=True):
        # The margined box's distance range to the plane n.x = w, with the plane's own margin:
        # where it reaches the plane the whole box counts (no tighter box is kept for planes).
        reach = half @ np.abs(n) + COINCIDENT_MARGIN * (abs(w) + row_max(np.abs(centre)))
        touch = glass & (np.abs(centre @ n - w) <= reach)
        contact_lo[touch], contact_hi[touch] = lo[touch], hi[touch]
    near = np.all(contact_lo <= contact_hi, axis=1)
    # Spheres: the contact box grown by the sphere's margin (the jumped segment's reach).
    grow = COINCIDENT_MARGIN * (np.abs(c).max(axis=1, keepdims=True) + r)
    sph_lo, sph_hi = contact_lo[n_tri:] - grow, contact_hi[n_tri:] + grow
    return near[:n_tri].astype(np.int32), _contact_rows(near[n_tri:], sph_lo, sph_hi)


def _contact_rows(near: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(S, 2, 4) float32 boxes, rounded outward; empty (+inf, -inf) where not near."""
    lo32, hi32 = _outward(lo, hi)
    out = np.zeros((len(near), 2, 4), np.float32)
    out[:, 0, :3] = np.where(near[:, None], lo32, np.inf)
    out[:, 1, :3] = np.where(near[:, None], hi32, -np.inf)
    return out


def _triangle_tangents(scene: Scene) -> np.ndarray:
    """dp/du per triangle as Mitsuba's meshes define it: the change of variables from
    barycentrics to the uv parameterisation, or the edge p1 - p0 without uvs."""
    parts = []
    for mesh in scene.meshes:
        p = mesh.positions.astype(np.float64)
        e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        tangent = e1
        if mesh.uvs is not None:
            uv = mesh.uvs.astype(np.float64)
            d0, d1 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
            det = d0[:, 0] * d1[:, 1] - d0[:, 1] * d1[:, 0]
            inv = np.divide(1.0, det, out=np.zeros_like(det), where=det != 0)
            tangent = (d1[:, 1:2] * e1 - d0[:, 1:2] * e2) * inv[:, None]
        out = np.zeros((len(p), 4), np.float32)
        out[:, :3] = tangent
        parts.append(out)
    return np.concatenate(parts) if parts else np.zeros((0, 4), np.float32)


def _parts(scene: Scene) -> list[Material]:
    """Every material record, blend partners included."""
    return [*scene.materials, *(m.blend[1] for m in scene.materials if m.blend is not None)]


def scene_maps(arrays: SceneArrays, scene: Scene) -> MapArrays:
    """The scene's texture and environment buffers (kernels/maps.cl), packed once."""
    if arrays.maps is None:
        arrays.maps = pack_maps(scene, len(arrays.tri_pos))
    return arrays.maps


def feature_defines(arrays: SceneArrays, scene: Scene) -> dict[str, object]:
    """Which code paths this scene needs: kernels compile only those."""
    parts = _parts(scene)
    kr = any(m.kr.max() > 0 for m in parts)
    kt = any(m.kt.max() > 0 for m in parts)
    return {
        "HAS_TRIANGLES": len(arrays.tri_pos) > 0,
        "HAS_SPHERES": len(arrays.spheres) > 0,
        "HAS_PLANES": len(arrays.planes) > 0,
        "HAS_VERTEX_NORMALS": arrays.tri_nrm is not None,
        "HAS_REFLECTION": kr or kt,  # total internal reflection needs the mirror path too
        "HAS_REFRACTION": kt,
        "HAS_COINCIDENT_FLAGS": kt,  # coincident_candidates' buffers (methods may drop HAS_REFRACTION)
        "HAS_AREA_LIGHTS": arrays.has_area_lights,
        "HAS_MOTION": arrays.has_motion,
        "HAS_PLASTIC": any(m.plastic for m in parts),  # kernels/bsdf.cl's coated lobe
        "HAS_CONDUCTORS": any(m.eta is not None for m in parts),  # their Fresnel term
        "HAS_BECKMANN": any(m.beckmann and m.roughness > 0 for m in parts),
        "HAS_THIN": any(m.thin for m in parts),
        "HAS_MASK": any(m.opacity < 1.0 for m in scene.materials),
        "HAS_BLEND": any(m.blend is not None for m in scene.materials),
        "HAS_ANISOTROPIC": arrays.tri_tangent is not None,  # microfacets with alpha_u != alpha_v
        "HAS_SPOT_LIGHTS": any(light.cone is not None for light in scene.lights),
        # kernels/packet.cl: a subtree only one ray of a packet enters is walked ray by ray
        "PACKET_SINGLE_RAY": len(arrays.tri_pos) + len(arrays.spheres) >= SINGLE_RAY_PRIMITIVES,
        **scene_maps(arrays, scene).defines,  # HAS_TEXTURES, HAS_UVS, HAS_UV_MAPPINGS, HAS_ENVMAP
    }


@dataclass
class DeviceScene:
    """The scene's buffers on one device, in kernel-argument order."""

    scene: Scene
    arrays: SceneArrays
    defines: dict[str, object]
    args: list = field(default_factory=list)
    upload_seconds: float = 0.0


def _as_float4(points: np.ndarray) -> np.ndarray:
    """(..., 3) -> (N, 4) float32: float4 loads are aligned, float3 ones are not."""
    flat = points.reshape(-1, 3)
    out = np.zeros((len(flat), 4), np.float32)
    out[:, :3] = flat
    return out


def plane_rows(arrays: SceneArrays) -> np.ndarray:
    """(P * 2, 4) float32: each plane's (n, w), then its bound (centre, radius^2; +inf where it
    has none), as kernels/scene.cl's planes buffer holds them."""
    return np.stack([arrays.planes, arrays.plane_disk], axis=1).reshape(-1, 4).astype(np.float32)


def leaf_positions(arrays: SceneArrays) -> np.ndarray:
    """(N * 3, 4) float32: the corners of each prim_refs slot's triangle, in slot order (a
    sphere's slot repeats triangle 0's): kernels/bvh.cl and packet.cl read a leaf's triangles
    from here in one contiguous run instead of from T scattered rows of tri_pos. Measured
    against reading tri_pos (path tracer, 8 lanes, AMD EPYC AVX2, ab_commits --pairs 7, same
    images): a 100k-triangle mesh 0.94 (diffuse) and 0.90 (glass) of the time, the Cornell box
    1.00. Costs 48 bytes a triangle more."""
    return _as_float4(arrays.tri_pos[np.maximum(arrays.prim_refs, 0)])


def _buffer(ctx: cl.Context, array: np.ndarray) -> cl.Buffer:
    data = np.ascontiguousarray(array)
    if data.nbytes == 0:  # OpenCL forbids empty buffers; the kernel never reads this one
        data = np.zeros(4, np.float32)
    flags = cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR
    return checked_buffer(
        ctx, flags, hostbuf=data, what="a scene buffer", hint="simplify the scene's meshes or textures"
    )


def bvh_width(device: Device, arrays: SceneArrays) -> int:
    """Children per BVH node (kernels/bvh.cl BVH_WIDTH): 8 on CPUs, where a single ray tests
    eight boxes in one float8 slab test and descends a third fewer levels, else 4. Measured
    against 4 (benchmarks/ab_commits.py --pairs 7-9, AMD EPYC Zen 5 AVX-512, same images): the
    100k-triangle mesh in the Cornell box 0.93 diffuse, 0.86 glass, matpreview 0.95, the Cornell
    box 0.96, cornell_caustic 0.97, shapes.xml 0.98, Whitted 0.93, photon 0.98, SPPM 0.96;
    spheres.toml 1.00; materials.xml (five primitives) 1.02-1.03. Scenes that move keep 4
    (distributed.toml took 1.03x the time with 8, twice), as do GPUs (unmeasured)."""
    return 8 if device.is_cpu and not arrays.has_motion else 4


def upload(
    device: Device, scene: Scene, arrays: SceneArrays | None = None, bvh_node_width: int | None = None
) -> DeviceScene:
    """Flatten (if needed) and copy the scene to the device (``bvh_node_width``: 4 or 8
    children per BVH node, else bvh_width's choice)."""
    arrays = arrays or flatten(scene)
    start = time.perf_counter()
    ctx = device.context
    defines = feature_defines(arrays, scene)
    width = bvh_width(device, arrays) if bvh_node_width is None else bvh_node_width
    defines["BVH_WIDTH"] = width
    args = [
        _buffer(ctx, pack_bvh(arrays.bvh, width)),
        _buffer(ctx, arrays.prim_refs),
        _buffer(ctx, arrays.materials),
        _buffer(ctx, arrays.lights),
        np.int32(arrays.num_lights),
        np.int32(len(arrays.planes)),
    ]
    if defines["HAS_TRIANGLES"]:
        args += [
            _buffer(ctx, _as_float4(arrays.tri_pos)),
            _buffer(ctx, arrays.tri_mat),
            _buffer(ctx, leaf_positions(arrays)),
        ]
    if defines["HAS_VERTEX_NORMALS"]:
        args.append(_buffer(ctx, arrays.tri_nrm))
    if defines.get("HAS_ANISOTROPIC"):
        args.append(_buffer(ctx, arrays.tri_tangent if len(arrays.tri_tangent) else np.zeros((1, 4), np.float32)))
    if defines["HAS_SPHERES"]:
        args += [_buffer(ctx, arrays.spheres), _buffer(ctx, arrays.sphere_mat)]
    if defines["HAS_PLANES"]:
        args += [_buffer(ctx, plane_rows(arrays)), _buffer(ctx, arrays.plane_mat)]
    if defines["HAS_AREA_LIGHTS"]:
        args += [
            _buffer(ctx, arrays.light_tris),
            _buffer(ctx, arrays.light_cdf),
            _buffer(ctx, arrays.tri_light),
            _buffer(ctx, arrays.sphere_light),
        ]
    if defines["HAS_MOTION"]:
        args += [_buffer(ctx, arrays.motions), _buffer(ctx, arrays.tri_motion), _buffer(ctx, arrays.sphere_motion)]
    if defines["HAS_COINCIDENT_FLAGS"]:
        args += [_buffer(ctx, arrays.tri_coincident), _buffer(ctx, arrays.sphere_contact)]
    args += [_buffer(ctx, a) for a in scene_maps(arrays, scene).buffers()]  # MAPS_PARAMS, last
    return DeviceScene(scene, arrays, defines, args, time.perf_counter() - start)
