"""Spheres of one material as one shape.

A wave's graph calls the code of every shape object alive (Dr.Jit's
symbolic calls trace each registered instance), so a scene of many spheres
pays for each of them in every wave: the SPD's sphereflake (``balls.nff``,
820 spheres) cost 98 ms a wave of 1024 lanes, of which 55 ms were the
graph's Python. Mitsuba's ``ellipsoids`` shape intersects any number of
spheres in closed form as one shape (3.2 ms a wave there).

It culls back faces (a ray that starts inside passes out unseen), has no
texture coordinates, cannot emit and cannot flip its normals: only spheres
of a BSDF that transmits nothing, with no emitter, no transform and outward
normals, go into it. The readers' dicts keep their spheres (``timebound
convert`` writes them as spheres); :func:`timebound.scenes.load_scene`
batches them.
"""

from __future__ import annotations

import mitsuba as mi
import numpy as np

#: Fewer spheres of a material than this stay spheres.
MIN_SPHERES = 2

#: Floats per ellipsoid in the shape's data: centre, scale, rotation (x, y, z, w).
_ROW = 10


def _batchable(shape) -> bool:
    if not (isinstance(shape, dict) and shape.get("type") == "sphere"):
        return False
    if "to_world" in shape or "emitter" in shape or shape.get("flip_normals", False):
        return False
    bsdf = shape.get("bsdf")
    if not isinstance(bsdf, mi.BSDF):
        return False
    passes = mi.BSDFFlags.Transmission | mi.BSDFFlags.Null
    return not (int(bsdf.flags()) & int(passes))


def batch_spheres(scene: dict) -> int:
    """Replace, in a scene dict, the spheres of each BSDF object (at least
    MIN_SPHERES of them) by one ``ellipsoids`` shape; returns how many
    spheres it replaced."""
    groups: dict[int, list[str]] = {}
    for key, shape in scene.items():
        if _batchable(shape):
            groups.setdefault(id(shape["bsdf"]), []).append(key)
    replaced = 0
    for index, keys in enumerate(keys for keys in groups.values() if len(keys) >= MIN_SPHERES):
        data = np.zeros((len(keys), _ROW), dtype=np.float32)
        data[:, 0:3] = [scene[key].get("center", (0.0, 0.0, 0.0)) for key in keys]
        data[:, 3:6] = np.array([float(scene[key].get("radius", 1.0)) for key in keys])[:, None]
        data[:, 9] = 1.0                                  # the identity rotation
        bsdf = scene[keys[0]]["bsdf"]
        for key in keys:
            del scene[key]
        # A flat tensor: Mitsuba takes (N * 10) as (N, 10), and tries no
        # other conversion on it.
        scene[f"spheres_{index}"] = {"type": "ellipsoids", "data": mi.TensorXf(data.ravel()),
                                     "extent": 1.0, "bsdf": bsdf}
        replaced += len(keys)
    return replaced
