"""What a scene needs, read before rendering, so the waves skip the rest.

``analyze(scene)`` describes the scene's BSDF lobes, emitter kinds and
extent. The scheduler turns it into switches of the wave kernel, each exact
(the converged image does not change; with the same seed it is the same
image to float precision):

* ``no-emitter-hits``: no emitter can be hit by a ray (only point, spot and
  directional lights, no environment), so intersections skip the emitter
  lookup, its MIS weight and its evaluation;
* ``no-light-sampling``: no lobe that light sampling can reach (every BSDF
  is a perfect mirror, glass or pass-through) or no emitter at all, so no
  emitter is sampled and no shadow ray is traced.

The random numbers those steps would have drawn are still drawn, so that a
specialised render traces the same paths as a general one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mitsuba as mi


@dataclass
class SceneNeeds:
    """A plain description of what a scene contains."""

    shapes: int
    lights: int
    lobes: list = field(default_factory=list)      # delta-reflection, delta-transmission, smooth, null
    #: Terms of classic BSDFs that only ``style="whitted"`` draws: "ambient",
    #: "straight-through" (transmission that filters whitted shadows).
    classic_terms: list = field(default_factory=list)
    emitters: dict = field(default_factory=dict)   # kind -> count
    emitters_hittable: bool = False
    environment: bool = False
    bbox_min: tuple = (0.0, 0.0, 0.0)
    bbox_max: tuple = (0.0, 0.0, 0.0)

    @property
    def scale(self) -> float:
        """Length of the scene's bounding-box diagonal."""
        return sum((b - a) ** 2 for a, b in zip(self.bbox_min, self.bbox_max)) ** 0.5

    @property
    def light_sampling_useful(self) -> bool:
        return self.lights > 0 and "smooth" in self.lobes

    def switches(self) -> list:
        """The exact specialisations this scene allows."""
        used = []
        if not self.emitters_hittable:
            used.append("no-emitter-hits")
        if not self.light_sampling_useful:
            used.append("no-light-sampling")
        return used

    def __str__(self):
        kinds = ", ".join(f"{n} {k}" for k, n in sorted(self.emitters.items())) or "none"
        return (f"{self.shapes} shapes, lobes: {', '.join(self.lobes) or 'none'}; emitters: "
                f"{kinds}; an emitter can be hit: {'yes' if self.emitters_hittable else 'no'}; "
                f"environment: {'yes' if self.environment else 'black'}; size "
                f"{self.scale:.3g}; switches: {', '.join(self.switches()) or 'none'}")


def _has(flags, flag) -> bool:
    return bool(int(flags) & int(flag))


def analyze(scene: mi.Scene) -> SceneNeeds:
    from .classic import ClassicBSDF
    lobes, classic_terms = set(), set()
    for shape in scene.shapes():
        bsdf = shape.bsdf()
        if bsdf is None:
            continue
        if isinstance(bsdf, ClassicBSDF):
            if bsdf.has_ambient:
                classic_terms.add("ambient")
            if bsdf.straight_through:
                classic_terms.add("straight-through")
        flags = bsdf.flags()
        if _has(flags, mi.BSDFFlags.DeltaReflection):
            lobes.add("delta-reflection")
        if _has(flags, mi.BSDFFlags.DeltaTransmission):
            lobes.add("delta-transmission")
        if _has(flags, mi.BSDFFlags.Smooth):
            lobes.add("smooth")
        if _has(flags, mi.BSDFFlags.Null):
            lobes.add("null")
    emitters, hittable = {}, False
    for emitter in scene.emitters():
        flags = emitter.flags()
        if _has(flags, mi.EmitterFlags.Infinite) or emitter.is_environment():
            kind = "environment" if not _has(flags, mi.EmitterFlags.DeltaDirection) \
                else "delta-direction"
        elif _has(flags, mi.EmitterFlags.Surface):
            kind = "area"
        elif _has(flags, mi.EmitterFlags.DeltaPosition):
            kind = "delta-position"
        elif _has(flags, mi.EmitterFlags.DeltaDirection):
            kind = "delta-direction"
        else:
            kind = "other"
        emitters[kind] = emitters.get(kind, 0) + 1
        hittable |= kind in ("area", "environment", "other")
    box = scene.bbox()
    return SceneNeeds(shapes=len(scene.shapes()), lights=len(scene.emitters()),
                      lobes=sorted(lobes), classic_terms=sorted(classic_terms),
                      emitters=emitters, emitters_hittable=hittable,
                      environment=scene.environment() is not None,
                      bbox_min=tuple(float(v) for v in box.min),
                      bbox_max=tuple(float(v) for v in box.max))
