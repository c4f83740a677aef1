"""Pixels that can see only the background.

A camera ray that meets no shape returns the background, which is the same
in every direction where there is no environment (black) or a constant one.
A pixel that the film's filter fills only from such rays develops to that
constant whatever its samples and however many there are, provided it has
one. So the samples of a pixel that reach only such pixels beyond the first
change nothing: the render plans one sample there instead of spp
(``one-sample-background``, :func:`single_sample_pixels`).

The test is conservative: a pixel is taken to see geometry unless its rays
provably miss every shape's bound. A pinhole camera's rays through a tile of
pixels fill the pyramid of the rays through its four corners; that pyramid misses
a bounding box when one of its four side planes has the box wholly outside,
and misses a sphere when the cone around it (the pyramid's axis, its widest
corner angle) stays clear of the sphere's cone.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from .analysis import vertex_positions

#: Shapes tested one by one, at most (the test costs a pass over the tiles
#: per shape); a scene with more keeps every sample.
MAX_BOUNDS = 64
#: Shapes whose ``bbox()`` Mitsuba derives from their parameters (for
#: ``Ellipsoids``, batched spheres, the box around them all). A mesh's
#: bound is read from its vertices: Mitsuba 3.9 leaves the ``bbox()`` of
#: meshes it merged (those sharing a BSDF) short of their vertices.
ANALYTIC = {"Sphere", "Rectangle", "Disk", "Cylinder", "Ellipsoids"}
#: Pixels (each way) of a tile tested as one: a tile's pyramid holds its
#: pixels', so a tile that misses every bound has them all miss; testing
#: tiles rather than pixels costs TILE^2 times less and loses at most a
#: tile's width of background around the silhouettes.
TILE = 4
#: Relative margin of every miss, far above the float32 rounding of the rays
#: the waves trace.
MARGIN = 1e-5

_cache: dict = {}


def single_sample_pixels(scene: mi.Scene, sensor: mi.Sensor) -> np.ndarray | None:
    """H x W bool: the pixels that need one sample only, because every pixel
    their samples splat into sees nothing but a constant background. None
    where the switch cannot apply (another camera than a pinhole
    ``perspective``, an environment that is not constant) or no pixel
    qualifies."""
    if (sensor.class_name() != "PerspectiveCamera" or sensor.needs_aperture_sample()
            or not constant_background(scene)):
        return None
    film = sensor.film()
    width, height = (int(v) for v in film.crop_size())
    # How many pixels beyond its own a sample splats into, each way.
    reach = max(0, math.ceil(float(film.rfilter().radius()) - 0.5))
    bounds = _bounds(scene)
    if bounds is None:
        return None
    origin, frame = _camera_rays(sensor, width, height, frame_only=True)
    key = (width, height, reach, origin.tobytes(), frame.tobytes(), bounds[0].tobytes(),
           bounds[1].tobytes(), bounds[2].tobytes())
    if key not in _cache:
        if len(_cache) >= 8:
            _cache.pop(next(iter(_cache)))
        _cache[key] = _compute(sensor, width, height, reach, bounds)
    return _cache[key]


def constant_background(scene: mi.Scene) -> bool:
    """Whether a ray that misses every shape returns the same light in every
    direction: no environment, or a ``constant`` one (whose radiance Mitsuba
    requires not to vary)."""
    env = scene.environment()
    return env is None or env.class_name() == "ConstantBackgroundEmitter"


def _compute(sensor, width, height, reach, bounds) -> np.ndarray | None:
    origin, corners = _camera_rays(sensor, width, height)
    sees = _may_see_geometry(origin, corners, *bounds)
    sees = np.repeat(np.repeat(sees, TILE, axis=0), TILE, axis=1)[:height, :width]
    # A pixel sees only the background if no pixel within ``reach`` may see
    # geometry; its samples reach only such pixels if none within 2 x reach does.
    single = ~_dilate(sees, 2 * reach)
    if not single.any():
        return None
    single.flags.writeable = False
    return single


def _camera_rays(sensor, width, height, frame_only=False):
    """The pinhole (float64) and the unit directions of the rays through the
    corners of the tiles (rows x columns x 3), or with ``frame_only``
    through three corners and the centre of the film (what determines all
    of them)."""
    if frame_only:
        u, v = np.array([0.0, 1.0, 0.0, 0.5]), np.array([0.0, 0.0, 1.0, 0.5])
    else:
        rows = np.minimum(np.arange(0, height + TILE, TILE), height) / height
        columns = np.minimum(np.arange(0, width + TILE, TILE), width) / width
        v, u = np.meshgrid(rows, columns, indexing="ij")
    ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(u.ravel(), v.ravel()), mi.Point2f(0.5))
    d = np.array(ray.d, dtype=np.float64).T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    origin = np.array(sensor.world_transform().matrix, dtype=np.float64)[:3, 3, 0]
    return origin, (d if frame_only else d.reshape(*u.shape, 3))


def _bounds(scene):
    """(centres, half extents, is-sphere) of the shapes' bounds, or None
    where they cannot all be trusted: more than MAX_BOUNDS shapes, or a
    shape that is neither a mesh nor one of the ANALYTIC ones."""
    count = dr.width(scene.shapes_dr())
    if count > MAX_BOUNDS:
        return None
    lo, hi, spheres = [], [], []
    for shape in scene.shapes() if count else []:
        if shape.is_mesh():
            if shape.vertex_count() == 0:
                continue
            low, high = _mesh_bound(shape)
            lo.append(low)
            hi.append(high)
        elif shape.class_name() in ANALYTIC:
            box = shape.bbox()
            lo.append([float(v) for v in box.min])
            hi.append([float(v) for v in box.max])
        else:
            return None
        spheres.append(shape.class_name() == "Sphere")
    lo, hi = np.array(lo).reshape(-1, 3), np.array(hi).reshape(-1, 3)
    return (lo + hi) / 2, (hi - lo) / 2, np.array(spheres, bool)


def _mesh_bound(shape) -> tuple[list, list]:
    """The lowest and highest vertex coordinates of a mesh, a coordinate at
    a time: this runs at every render, and numpy reduces an N x 3 array
    along its first axis about 15 times slower (0.47 against 0.03 ms for
    the 6768 vertices of ``teapot.nff``)."""
    points = vertex_positions(shape)
    return ([float(points[:, k].min()) for k in range(3)],
            [float(points[:, k].max()) for k in range(3)])


def _may_see_geometry(origin, corners, centres, halves, spheres) -> np.ndarray:
    """Which cells of a grid of ray ``corners`` (the tiles) have a pyramid
    of rays that may meet some bound (all shapes at once: cells x shapes)."""
    shape = corners.shape[0] - 1, corners.shape[1] - 1
    ring = [c.reshape(-1, 3) for c in (corners[:-1, :-1], corners[:-1, 1:],
                                      corners[1:, 1:], corners[1:, :-1])]
    axis = sum(ring)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    # The widest angle from the axis to a corner.
    spread = np.arccos(np.clip(np.min([np.einsum("ck,ck->c", axis, c) for c in ring], axis=0),
                               -1.0, 1.0))
    to_centre = centres - origin
    distance = np.linalg.norm(to_centre, axis=1)
    sees = np.zeros(len(axis), bool)
    if spheres.any():
        radius = halves[spheres, 0] * (1 + MARGIN)
        if np.any(distance[spheres] <= radius):
            return np.ones(shape, bool)             # the camera is inside a sphere
        angle = np.arccos(np.clip(axis @ (to_centre[spheres] / distance[spheres, None]).T,
                                  -1.0, 1.0))
        sees |= np.any(angle <= spread[:, None] + np.arcsin(radius / distance[spheres])
                       + MARGIN, axis=1)
    boxes = ~spheres
    if boxes.any():
        # Outside a side plane: the farthest corner of the box along the
        # plane's inward normal is still behind it.
        extent = distance[boxes] + np.linalg.norm(halves[boxes], axis=1)
        outside = np.zeros((len(axis), int(boxes.sum())), bool)
        for a, b in zip(ring, ring[1:] + ring[:1]):
            n = np.cross(a, b)
            n *= np.sign(np.einsum("ck,ck->c", n, axis))[:, None]
            reach = n @ to_centre[boxes].T + np.abs(n) @ halves[boxes].T
            outside |= reach < -MARGIN * np.linalg.norm(n, axis=1)[:, None] * extent
        sees |= np.any(~outside, axis=1)
    return sees.reshape(shape)


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """``mask`` grown by ``radius`` pixels each way (a square neighbourhood)."""
    out = mask.copy()
    for axis in (0, 1):
        grown = out.copy()
        for shift in range(1, radius + 1):
            if axis == 0:
                grown[shift:] |= out[:-shift]
                grown[:-shift] |= out[shift:]
            else:
                grown[:, shift:] |= out[:, :-shift]
                grown[:, :-shift] |= out[:, shift:]
        out = grown
    return out
