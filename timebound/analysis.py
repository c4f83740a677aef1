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
  emitter is sampled and no shadow ray is traced;
* ``no-light-mis``: every light is a point, spot or directional one, which
  BSDF sampling can never hit, so light sampling's MIS weight is 1: the
  BSDF's pdf for the light's direction is neither computed nor weighed;
* ``no-mixed-lobes``: every BSDF lobe is smooth, or every one is delta
  (mirrors, glass, pass-through), so what kind of lobe a vertex has is
  known before rendering: no flag tests, the record's delta flag is not
  carried, and where every lobe is delta (a path seen by delta bounces
  only) an emitter hit needs no MIS at all: no emitter pdf is evaluated;
* ``no-transmission``: no BSDF lets light through (not even a null
  pass-through), so no ray is refracted: the relative index of refraction
  stays 1 (neither updated nor read by Russian roulette), and
  ``split_delta``, which splits a hit only where a transmitted child
  exists, keeps no branch slot in the records;
* ``no-occlusion``: nothing can block a shadow ray where the light it
  carries could be reflected: the scene is one shape that is not an
  emitter, either flat (a segment leaving a plane never meets it again) or
  convex with outward normals, a one-sided BSDF and no transmission (a
  shadow ray it could block points into the body, where that BSDF reflects
  nothing). Emitters are sampled as before; no shadow ray is traced;
* ``one-sample-background`` (:mod:`timebound.background`, which looks at
  the camera too): pixels whose samples can reach only pixels that see
  nothing but a constant background (none, or a ``constant`` environment)
  take their first sample only; the later passes skip them.

The random numbers those steps would have drawn are still drawn, so that a
specialised render traces the same paths as a general one. (Where waves
group rays differently, as with ``one-sample-background``, Embree may turn a
ray that grazes a mesh's edge the other way: a few paths differ, as between
two renders with different wave sizes.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mitsuba as mi
import numpy as np


#: Every switch, in the order the report lists them.
SWITCHES = ("no-emitter-hits", "no-light-sampling", "no-light-mis", "no-mixed-lobes",
            "no-transmission", "no-occlusion", "one-sample-background")
#: Emitter kinds that BSDF sampling can never hit.
DELTA_EMITTERS = ("delta-position", "delta-direction")


def allowed_switches(specialize) -> tuple:
    """The switches the ``specialize`` option allows: all (True), none
    (False), or those named (a sequence, or a string of comma-separated
    names, as an XML property holds it)."""
    if specialize is True:
        return SWITCHES
    if specialize is False:
        return ()
    names = specialize.split(",") if isinstance(specialize, str) else specialize
    try:
        names = [str(name).strip() for name in names]
    except TypeError:
        names = None
    if names is None or any(name not in SWITCHES for name in names if name):
        raise ValueError(f"specialize: expected true, false or switches among "
                         f"{', '.join(SWITCHES)}, got {specialize!r}")
    return tuple(s for s in SWITCHES if s in names)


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
    #: Whether any BSDF lets light through the surface (null pass-through
    #: included: ``split_delta`` takes it for a transmitted child).
    transmission: bool = False
    #: Whether any shadow ray could be blocked where its light would count.
    occlusion: bool = True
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

    @property
    def lobe_kind(self) -> str:
        """"smooth" where every lobe is smooth, "delta" where none is (mirror,
        glass, pass-through), "mixed" otherwise (or without any BSDF)."""
        if self.lobes == ["smooth"]:
            return "smooth"
        return "delta" if self.lobes and "smooth" not in self.lobes else "mixed"

    def switches(self) -> list:
        """The exact specialisations this scene allows, in SWITCHES order."""
        used = []
        if not self.emitters_hittable:
            used.append("no-emitter-hits")
        if not self.light_sampling_useful:
            used.append("no-light-sampling")
        elif all(kind in DELTA_EMITTERS for kind in self.emitters):
            used.append("no-light-mis")
        if self.lobe_kind != "mixed":
            used.append("no-mixed-lobes")
        if self.lobes and not self.transmission:
            used.append("no-transmission")
        if self.light_sampling_useful and not self.occlusion:
            used.append("no-occlusion")
        return used

    def __str__(self):
        kinds = ", ".join(f"{n} {k}" for k, n in sorted(self.emitters.items())) or "none"
        return (f"{self.shapes} shapes, lobes: {', '.join(self.lobes) or 'none'}; emitters: "
                f"{kinds}; an emitter can be hit: {'yes' if self.emitters_hittable else 'no'}; "
                f"anything can block a shadow ray: {'yes' if self.occlusion else 'no'}; "
                f"transmission: {'yes' if self.transmission else 'no'}; "
                f"environment: {'yes' if self.environment else 'black'}; size "
                f"{self.scale:.3g}; switches: {', '.join(self.switches()) or 'none'}")


def _has(flags, flag) -> bool:
    return bool(int(flags) & int(flag))


def analyze(scene: mi.Scene) -> SceneNeeds:
    from .classic import ClassicBSDF
    lobes, classic_terms = set(), set()
    transmission = False
    shapes = scene.shapes()
    # Each BSDF once: the SPD's sphereflake has 7382 shapes and two BSDFs.
    bsdfs = {id(b): b for b in (shape.bsdf() for shape in shapes) if b is not None}
    for bsdf in bsdfs.values():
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
        transmission |= _has(flags, mi.BSDFFlags.Transmission)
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
    occlusion = len(shapes) != 1 or not _cannot_shadow_itself(shapes[0])
    return SceneNeeds(shapes=len(shapes), lights=len(scene.emitters()),
                      lobes=sorted(lobes), classic_terms=sorted(classic_terms),
                      emitters=emitters, emitters_hittable=hittable,
                      transmission=transmission, occlusion=occlusion,
                      environment=scene.environment() is not None,
                      bbox_min=tuple(float(v) for v in box.min),
                      bbox_max=tuple(float(v) for v in box.max))


def _cannot_shadow_itself(shape) -> bool:
    """Whether a shape alone can block no shadow ray whose light its BSDF
    would reflect: flat, or convex with outward (geometric) normals and a
    one-sided BSDF that transmits nothing."""
    if shape.is_emitter() or shape.bsdf() is None:
        return False
    flags = shape.bsdf().flags()
    opaque_front = not (_has(flags, mi.BSDFFlags.BackSide) or _has(flags, mi.BSDFFlags.Transmission)
                        or _has(flags, mi.BSDFFlags.Null))
    name = shape.class_name()
    if name in ("Disk", "Rectangle"):
        return True
    if name == "Sphere":
        return opaque_front and _normals_point_out(shape, shape.bbox().center())
    if not shape.is_mesh() or shape.face_count() * shape.vertex_count() > 1 << 22:
        return False                # (the convexity test is quadratic)
    arrays = _mesh_arrays(shape)
    if arrays is None or len(arrays[2]) == 0:
        return False
    points, normals, faces = arrays
    a, b, c = (points[faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1)
    keep = length > 0
    n, a = n[keep] / length[keep, None], a[keep]
    tolerance = 1e-5 * max(float(np.ptp(points, axis=0).max()), 1e-30)
    # Signed distances of every vertex to every face's plane.
    side = n @ points.T - np.einsum("fk,fk->f", n, a)[:, None]
    if np.all(np.abs(side) <= tolerance):
        return True                                    # planar
    convex = np.all(np.all(side <= tolerance, axis=1) | np.all(side >= -tolerance, axis=1))
    if not (opaque_front and convex and _normals_point_out(shape, points.mean(axis=0))):
        return False
    if normals is not None:
        # Shading normals must be the geometric ones, or a light just below
        # the face would count and yet be blocked by the body.
        face_normals = np.repeat(n, 3, axis=0)
        corner = normals[faces[keep].ravel()]
        if np.any(np.abs(np.einsum("ck,ck->c", corner, face_normals)) < 1 - 1e-6):
            return False
    return True


def _normals_point_out(shape, centre) -> bool:
    """Whether the shading normals at a few points of a convex shape point
    away from a point inside it (flip_normals turns them in)."""
    samples = mi.Point2f(np.linspace(0.05, 0.95, 16), np.linspace(0.95, 0.05, 16) ** 2)
    ps = shape.sample_position(0.0, samples)
    outward = np.array(ps.p) - np.asarray(centre, np.float64)[:, None]
    return bool(np.all(np.einsum("ki,ki->i", np.array(ps.n), outward) > 0))


def vertex_positions(shape) -> np.ndarray:
    """A mesh's vertex positions (V x 3, float64)."""
    return np.asarray(shape.vertex_positions_buffer(), np.float64).reshape(-1, 3)


def _mesh_arrays(shape):
    """Vertex positions, vertex normals (or None) and faces of a mesh; None
    where the mesh does not expose them."""
    params = mi.traverse(shape)
    if "vertex_positions" not in params or "faces" not in params:
        return None
    points = vertex_positions(shape)
    faces = np.array(params["faces"], np.int64).reshape(-1, 3)
    normals = None
    if shape.has_vertex_normals():
        normals = np.array(params["vertex_normals"], np.float64).reshape(-1, 3)
    return points, normals, faces
