"""Writes docs/tachyon.png: timebound's whitted style (left) beside
Tachyon's own render (right) for each of Tachyon's example scenes, 256x256
halved. Run from the repository root with ../shared/scenes/tachyon present:

    .venv/bin/python docs/tachyon_side_by_side.py
"""

import warnings
from pathlib import Path

import mitsuba as mi
import numpy as np

import timebound
from timebound.scenes import to_dict_with_info

TACHYON = Path(__file__).resolve().parents[2] / "shared" / "scenes" / "tachyon"
SCENES = {"2balls.dat": 64, "transtest.dat": 64, "teapot.dat": 64, "sc98.dat": 64,
          "balls.dat": 8}


def whitted(name: str, spp: int) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene_dict, info = to_dict_with_info(TACHYON / name)
    scene_dict["sensor"]["film"].update(width=256, height=256, rfilter={"type": "box"})
    result = timebound.render(scene_dict, spp=spp, seed=1, style="whitted",
                              background=info.background, max_depth=info.max_depth,
                              reconstruct="none")
    return np.clip(result.image, 0.0, 1.0)


def halve(image: np.ndarray) -> np.ndarray:
    return image.reshape(128, 2, 128, 2, 3).mean(axis=(1, 3))


rows = []
for name, spp in SCENES.items():
    reference = np.array(mi.Bitmap(str(TACHYON / "reference" / name.replace(".dat", ".png")))
                         .convert(mi.Bitmap.PixelFormat.RGB), dtype=np.float32) / 255.0
    rows.append(np.concatenate([halve(whitted(name, spp)), halve(reference)], axis=1))
out = (np.concatenate(rows, axis=0) * 255 + 0.5).astype(np.uint8)
# Tachyon's PNGs hold its frame buffer as it is: write ours the same way.
mi.Bitmap(out, pixel_format=mi.Bitmap.PixelFormat.RGB).write(
    str(Path(__file__).parent / "tachyon.png"))
