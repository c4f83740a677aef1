"""Shared test helpers: small scenes, and the statistical comparison of two
renderers' per-pixel means over independent seeds."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import timebound  # noqa: F401  (sets the variant, registers the plugin)
import mitsuba as mi

SCENES = Path(__file__).resolve().parents[1] / "scenes"
SHARED = Path(__file__).resolve().parents[2] / "shared"


def shipped(name: str, **params) -> mi.Scene:
    """A scene of ``scenes/`` at test size (XML defaults overridden)."""
    return mi.load_file(str(SCENES / name), **{k: str(v) for k, v in params.items()})


def mirror_glass_scene(res: int = 24) -> dict:
    """Point lights, a mirror sphere, a glass sphere and a diffuse floor."""
    return {
        "type": "scene",
        "sensor": {
            "type": "perspective", "fov": 45,
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 1.5, 5], target=[0, 0.6, 0],
                                                         up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "pixel_format": "rgb",
                     "rfilter": {"type": "gaussian"}},
            "sampler": {"type": "independent", "sample_count": 16},
        },
        "mirror": {"type": "sphere", "center": [-1.0, 0.7, 0], "radius": 0.7,
                   "bsdf": {"type": "conductor"}},
        "glass": {"type": "sphere", "center": [1.0, 0.7, 0.3], "radius": 0.7,
                  "bsdf": {"type": "dielectric", "int_ior": 1.5}},
        "floor": {"type": "rectangle",
                  "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(6),
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.6, 0.6, 0.5]}}},
        "light1": {"type": "point", "position": [-2, 4, 3], "intensity": {"type": "rgb", "value": 30}},
        "light2": {"type": "spot", "to_world": mi.ScalarTransform4f().look_at(
            origin=[3, 4, 1], target=[0, 0, 0], up=[0, 1, 0]),
            "intensity": {"type": "rgb", "value": 40}, "cutoff_angle": 40},
    }


def front_view(res: int = 8, **shapes) -> mi.Scene:
    """These shapes seen by an orthographic camera at z = 5 looking down -z
    (the view spans -1..1), box-filtered: every pixel sees what is straight
    ahead of it."""
    look = mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0])
    return mi.load_dict({"type": "scene",
                         "sensor": {"type": "orthographic", "to_world": look,
                                    "film": {"type": "hdrfilm", "width": res, "height": res,
                                             "rfilter": {"type": "box"}}},
                         **shapes})


def envmap_scene(res: int = 20) -> dict:
    """A diffuse floor and a rough plastic sphere under an environment map
    (a bright patch of sky over a dim gradient, made in code)."""
    h, w = 16, 32
    theta = np.linspace(0, 1, h)[:, None, None]
    sky = np.broadcast_to(np.concatenate([0.3 + 0.5 * theta, 0.4 + 0.3 * theta,
                                          0.6 - 0.2 * theta], axis=2), (h, w, 3)).copy()
    sky[3:6, 5:9] = [8.0, 7.0, 5.0]
    return {
        "type": "scene",
        "sensor": {
            "type": "perspective", "fov": 50,
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 1, 4], target=[0, 0.5, 0],
                                                         up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "pixel_format": "rgb"},
            "sampler": {"type": "independent", "sample_count": 16},
        },
        "sky": {"type": "envmap", "bitmap": mi.Bitmap(sky.astype(np.float32))},
        "ball": {"type": "sphere", "center": [0, 0.6, 0], "radius": 0.6,
                 "bsdf": {"type": "roughplastic", "alpha": 0.3,
                          "diffuse_reflectance": {"type": "rgb", "value": [0.6, 0.2, 0.1]}}},
        "floor": {"type": "rectangle",
                  "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(5),
                  "bsdf": {"type": "diffuse"}},
    }


def meshes(scene_dict: dict) -> list:
    """The in-memory meshes of a scene dict made by a scene reader."""
    return [v for v in scene_dict.values() if isinstance(v, mi.Mesh)]


def mesh_arrays(mesh) -> dict:
    """A mesh's positions, faces and, where it has them, normals and uv."""
    params = mi.traverse(mesh)
    out = {"positions": np.array(params["vertex_positions"]).reshape(-1, 3),
           "faces": np.array(params["faces"]).reshape(-1, 3)}
    if mesh.has_vertex_normals():
        out["normals"] = np.array(params["vertex_normals"]).reshape(-1, 3)
    if mesh.has_vertex_texcoords():
        out["uv"] = np.array(params["vertex_texcoords"]).reshape(-1, 2)
    return out


def per_seed_means(render_one, seeds) -> np.ndarray:
    """Stack of images, one per seed: shape (seeds, H, W, 3)."""
    return np.stack([np.asarray(render_one(seed), dtype=np.float64)[..., :3] for seed in seeds])


def compare_means(a: np.ndarray, b: np.ndarray, z_max: float = 4.5,
                  outlier_share: float = 0.01):
    """Do two stacks of independent renders (seeds x H x W x 3) estimate the
    same image? Per pixel and channel, Welch's statistic
    ``z = (mean_a - mean_b) / sqrt(var_a/n_a + var_b/n_b)`` uses the
    variance measured over the seeds. With n = 8 seeds per side a |z| above
    4.5 has a probability below 0.1% for matching means, so more than 1% of
    such values (with a floor of two, so that one firefly cannot decide) is a
    real difference; and the same statistic on the whole image's mean (the
    seeds' image means and their variance) must stay below 4.5 too, which
    catches a small bias spread over every pixel. Returns a dict of the
    figures for the failure message."""
    na, nb = len(a), len(b)
    mean_a, mean_b = a.mean(0), b.mean(0)
    # Float32 accumulation in the film (in whatever order the atomics land)
    # leaves each estimate uncertain by a few ulps even where the samples do
    # not vary at all (a constant sky): that floor joins the sampling error.
    rounding = 1e-5 * np.maximum(np.abs(mean_a), np.abs(mean_b)) + 1e-7
    se = np.sqrt(a.var(0, ddof=1) / na + b.var(0, ddof=1) / nb + rounding ** 2)
    diff = np.abs(mean_a - mean_b)
    z = diff / se
    outliers = int(np.count_nonzero(z > z_max))
    allowed = max(2, int(outlier_share * z.size))
    image_a, image_b = a.mean(axis=(1, 2, 3)), b.mean(axis=(1, 2, 3))
    image_rounding = 1e-5 * max(abs(image_a.mean()), abs(image_b.mean())) + 1e-9
    image_se = math.sqrt(image_a.var(ddof=1) / na + image_b.var(ddof=1) / nb
                         + image_rounding ** 2)
    image_z = abs(image_a.mean() - image_b.mean()) / image_se
    rel = abs(image_a.mean() - image_b.mean()) / max(abs(image_b.mean()), 1e-12)
    figures = {"outliers": outliers, "allowed": allowed, "max_z": float(z.max()),
               "image_z": float(image_z), "mean_rel_diff": float(rel)}
    return outliers <= allowed and image_z <= z_max, figures


@pytest.fixture(scope="session")
def path_integrator():
    def make(max_depth=-1, hide_emitters=False):
        return mi.load_dict({"type": "path", "max_depth": max_depth,
                             "hide_emitters": hide_emitters})
    return make
