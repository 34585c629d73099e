"""Monte Carlo path tracing (slides 25-26): next-event estimation and BSDF sampling combined
by MIS, Russian roulette; Mitsuba 3's `path` semantics (max_depth counts segments)."""

from __future__ import annotations

from ..scene import Settings

ENTRY = "path.cl"
KERNEL = "render_path"
ALWAYS_JITTER = True  # a box filter: every sample lands uniformly inside its pixel


def defines(settings: Settings) -> dict[str, object]:
    return {"MAX_DEPTH": settings.max_depth, "RR_DEPTH": settings.rr_depth}
