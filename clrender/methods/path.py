"""Monte Carlo path tracing (slides 25-26): next-event estimation and BSDF sampling combined
by MIS, Russian roulette; Mitsuba 3's `path` semantics (max_depth counts segments). One kernel,
kernels/path.cl, written over a lane width: one path per work-item on GPUs, 8 or 16 paths per
work-item (vector lanes, packet traversal) on CPU devices."""

from __future__ import annotations

import numpy as np

from ..device_scene import LIGHT_AREA_TRIANGLES, LIGHT_KIND, is_glossy, is_lambert, is_specular
from ..render import LANE_GROUP, ImageKernel, LaneRenderer, lane_items
from ..scene import Settings

# Each work-item works through up to PIXEL_TILES tiles of lanes in a row (kernels/lanes.cl's
# pixel queue): a lane whose pixel is done takes another of them instead of waiting for its
# tile's slowest.
PIXEL_TILES = 16
# ... and fewer where the film would give a compute unit under this many work-groups.
GROUPS_PER_UNIT = 4


def film_queue_tiles(film_tiles: int, compute_units: int) -> int:
    """Tiles a work-item of the pixel queue takes on a film of `film_tiles` tiles: the most, up
    to PIXEL_TILES, that still give every compute unit GROUPS_PER_UNIT work-groups (of
    LANE_GROUP items), else 1. At 16 tiles a 32 x 32 film was one work-group of 4
    items: one core of two did all the work (2 tiles: 8 groups, 0.61-0.64 of the time)."""
    wanted = GROUPS_PER_UNIT * max(1, compute_units)
    for tiles in range(PIXEL_TILES, 1, -1):
        items = -(-film_tiles // tiles)
        if -(-items // LANE_GROUP) >= wanted:
            return tiles
    return 1


def lambert_lanes(dscene) -> bool:
    """kernels/path.cl's vector vertex applies: some triangle's, sphere's or plane's material is
    MAT_LAMBERT or MAT_GLOSSY (vector_material) and nothing moves. Lanes that hit anything
    else shade alone."""
    if dscene.defines.get("HAS_MOTION"):
        return False
    arrays = dscene.arrays
    used = np.unique(np.concatenate([arrays.tri_mat, arrays.sphere_mat, arrays.plane_mat]))
    return any(vector_material(dscene.scene.materials[i]) for i in used)


def vector_material(m) -> bool:
    """The vector vertex shades m: Lambertian, or a rough mirror or a plastic (device_scene.is_glossy)."""
    return is_lambert(m) or is_glossy(m)


def lambert_spheres(dscene) -> bool:
    """Some sphere that is no area light has a MAT_LAMBERT or MAT_GLOSSY material: the vector
    vertex takes sphere hits too (LANE_LAMBERT_SPHERES; without, it is compiled for triangles
    alone, whose selects cost the caustic box, whose spheres are glass and a mirror, 1.08x)."""
    arrays = dscene.arrays
    plain = arrays.sphere_mat[arrays.sphere_light < 0]
    return any(vector_material(dscene.scene.materials[i]) for i in np.unique(plain))


def lambert_planes(dscene) -> bool:
    """Some plane has a MAT_LAMBERT or MAT_GLOSSY material: the vector vertex takes plane hits
    too (LANE_LAMBERT_PLANES)."""
    return any(vector_material(dscene.scene.materials[i]) for i in np.unique(dscene.arrays.plane_mat))


def glossy_lanes(dscene) -> bool:
    """The vector vertex shades rough mirrors too (LANE_GLOSSY): some triangle's, sphere's or
    plane's material is MAT_GLOSSY (device_scene.is_glossy), and the vector vertex applies."""
    arrays = dscene.arrays
    used = np.unique(np.concatenate([arrays.tri_mat, arrays.sphere_mat, arrays.plane_mat]))
    return lambert_lanes(dscene) and any(is_glossy(dscene.scene.materials[i]) for i in used)


def specular_lanes(dscene) -> bool:
    """kernels/path.cl's vector specular vertex applies (with the Lambertian one's layout:
    lambert_lanes): some triangle's or sphere's material is MAT_SPECULAR
    (device_scene.is_specular)."""
    arrays = dscene.arrays
    used = np.unique(np.concatenate([arrays.tri_mat, arrays.sphere_mat]))
    return lambert_lanes(dscene) and any(is_specular(dscene.scene.materials[i]) for i in used)


def vector_lights(dscene) -> bool:
    """Every light is a point light without a cone, a directional light or a triangle area
    light whose emission is untextured, besides a lat-long environment sampled as a light
    (HAS_ENV_SAMPLING, kernels/path.cl NEE_LIGHTS): the vector vertex samples them in vector
    form (kernels/path.cl lambert_next_event)."""
    if dscene.defines.get("HAS_SPOT_LIGHTS"):
        return False
    lights = dscene.arrays.lights[: dscene.arrays.num_lights]
    kinds = lights[:, 0, 3]
    if not np.all(np.isin(kinds, (LIGHT_KIND["point"], LIGHT_KIND["directional"], LIGHT_AREA_TRIANGLES))):
        return False
    materials = lights[kinds == LIGHT_AREA_TRIANGLES, 2, 3].view(np.int32)
    return not any("emission" in dscene.scene.materials[i].textures for i in materials)


def path_kernel(
    lanes: int,
    lambert: bool,
    lane_lights: bool = False,
    specular: bool = False,
    delta_lights: bool = True,
    spheres: bool = False,
    planes: bool = False,
    glossy: bool = False,
) -> ImageKernel:
    """kernels/path.cl at `lanes` paths per work-item, Lambertian vertices in vector form where
    `lambert` (on spheres too where `spheres`, on planes where `planes`), their light samples
    too where `lane_lights` (point and directional lights among them where `delta_lights`:
    without, the light kind is not read), rough mirrors in it where `glossy`, and specular
    vertices where `specular` (both need `lambert`)."""
    defines = LaneRenderer.lane_defines(lanes)
    if lanes > 1 and lambert:
        defines["LANE_LAMBERT"] = True
        defines["LANE_LAMBERT_SPHERES"] = spheres
        defines["LANE_LAMBERT_PLANES"] = planes
        defines["LANE_LIGHTS"] = lane_lights
        defines["LANE_DELTA_LIGHTS"] = lane_lights and delta_lights
        defines["LANE_SPECULAR"] = specular
        defines["LANE_GLOSSY"] = glossy
    defines["PIXEL_QUEUE"] = lanes > 1
    return ImageKernel("path.cl", "render_path", defines, lanes, PIXEL_TILES if lanes > 1 else 1)


class PathRenderer(LaneRenderer):
    """``lanes`` picks the paths per work-item (1, 8 or 16; default: 1 on GPUs, the CPU's
    vector width on CPU devices); ``variants=False`` is ``lanes=1`` (the scalar form, for
    comparisons)."""

    name = "path"
    entry = "path.cl"
    kernel_name = "render_path"
    always_jitter = True  # a box filter: every sample lands uniformly inside its pixel

    @classmethod
    def defines(cls, settings: Settings) -> dict[str, object]:
        return {"MAX_DEPTH": settings.max_depth, "RR_DEPTH": settings.rr_depth, "HIDE_EMITTERS": settings.hide_emitters}

    def __init__(self, scene, *, variants: bool = True, lanes: int | None = None, **options) -> None:
        self.variants = variants
        super().__init__(scene, lanes=lanes if variants or lanes is not None else 1, **options)

    def choose_kernel(self) -> ImageKernel:
        """Lanes as asked, else 1 on GPUs and the CPU's width on CPU devices; the vector
        Lambertian vertex where it covers the scene."""
        lanes = self.lane_width()
        d = self.dscene
        delta = bool(np.any(d.arrays.lights[: d.arrays.num_lights, 0, 3] != LIGHT_AREA_TRIANGLES))
        return path_kernel(
            lanes,
            lambert_lanes(d),
            vector_lights(d),
            specular_lanes(d),
            delta,
            lambert_spheres(d),
            lambert_planes(d),
            glossy_lanes(d),
        )

    def queue_tiles(self) -> int:
        """The pixel queue's length on this film and device (film_queue_tiles)."""
        kernel = self.image_kernel
        if kernel.pixel_tiles == 1:
            return 1
        film_tiles = lane_items(self.width, self.height, kernel.pixels_per_item)
        return film_queue_tiles(film_tiles, self.device.info.compute_units)

    def image_args(self) -> list:
        return [np.int32(self.pixel_tiles)]
