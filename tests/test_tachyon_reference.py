"""Tachyon's own renders of its example scenes (``reference/*.png``, 256x256,
no antialiasing) are matched by ``style="whitted"`` with the file's
background: in mean colour, and in structure by FLIP.

The bounds, from what the two renderers can and cannot share:

* FLIP against Tachyon's image below that of Mitsuba's ``path`` style (the
  whitted style is the one that draws these scenes as Tachyon does), and
  below 0.6 times that of a flat image of the reference's mean colour (the
  structure is there: measured 0.13-0.47 times, the noise of 8-16 spp
  included);
* the mean colour within 0.12 per channel (measured at most 0.106, on the
  teapot): the lights are Tachyon's (``classic_light``, no falloff), the
  shading terms and the filtered shadows too, but a material that would
  reflect more than it receives is scaled down (the teapot's floor, Kd = Ks
  = 0.5 with a broad highlight, by 1.17: a path tracer diverges on it
  otherwise), and wood and the other procedural textures fall back to the
  colour, as the reader warns.

Tachyon writes its frame buffer to PNG without a transfer curve, so the
PNG's values compare with the linear render directly.
"""

import warnings
from pathlib import Path

import mitsuba as mi
import numpy as np
import pytest

import timebound
from timebound import metrics
from timebound.scenes import to_dict_with_info

TACHYON = Path(__file__).resolve().parents[2] / "shared" / "scenes" / "tachyon"
#: Scene -> samples per pixel (the sphereflake is the slow one).
SCENES = {"2balls.dat": 16, "transtest.dat": 16, "teapot.dat": 16, "sc98.dat": 16,
          "balls.dat": 8}
needs_tachyon = pytest.mark.skipif(not (TACHYON / "reference").is_dir(),
                                   reason=f"Tachyon's reference renders not found in {TACHYON}")


def _render(name: str, spp: int, style: str) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the readers' notes are tested elsewhere
        scene_dict, info = to_dict_with_info(TACHYON / name)
    film = scene_dict["sensor"]["film"]
    film.update(width=256, height=256, rfilter={"type": "box"}, pixel_format="rgba")
    scene = mi.load_dict(scene_dict)
    options = {"background": info.background} if style == "whitted" else {}
    result = timebound.render(scene, spp=spp, seed=1, style=style, max_depth=info.max_depth,
                              reconstruct="none", **options)
    rgba = np.array(result.tensor)
    # Path's camera misses are transparent: show them on the background.
    rgb = rgba[..., :3] + (1.0 - rgba[..., 3:4]) * np.asarray(info.background)
    return np.clip(rgb, 0.0, 1.0).astype(np.float32)


@needs_tachyon
@pytest.mark.parametrize("name", SCENES)
def test_whitted_matches_tachyons_render(name):
    reference = np.array(mi.Bitmap(str(TACHYON / "reference" / name.replace(".dat", ".png")))
                         .convert(mi.Bitmap.PixelFormat.RGB), dtype=np.float32) / 255.0
    whitted = _render(name, SCENES[name], "whitted")
    path = _render(name, SCENES[name], "path")
    flat = np.broadcast_to(reference.mean(axis=(0, 1)), reference.shape).copy()
    error = {k: metrics.flip(v, reference, hdr=False)
             for k, v in (("whitted", whitted), ("path", path), ("flat", flat))}
    assert error["whitted"] < error["path"], error
    assert error["whitted"] < 0.6 * error["flat"], error
    mean_difference = np.abs(whitted.mean(axis=(0, 1)) - reference.mean(axis=(0, 1)))
    assert mean_difference.max() <= 0.12, (mean_difference, error)
