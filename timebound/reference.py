"""Converged references: Mitsuba ``path`` renders of a scene, cached on disk.

Every error is measured against what Mitsuba's ``path`` converges to. A
reference takes seconds to minutes, so it is cached under a key made of the
scene file's content (and of the files it includes), the code that reads it
(:func:`code_digest`), the XML parameters and the render settings; change
any of them and it is rendered anew. The
metadata beside it records the spp and the noise left in it, estimated from
two independent halves (the relMSE of the average against the truth is
about a quarter of the relMSE between the halves).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import mitsuba as mi
import numpy as np

from . import metrics

_INCLUDE = re.compile(rb'<include\s+filename="([^"]+)"')


def cache_dir() -> Path:
    root = os.environ.get("TIMEBOUND_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "timebound")
    return Path(root) / "references"


def scene_digest(path: Path, seen=None) -> str:
    """Hash of a scene file and, recursively, of the XML files it includes."""
    seen = set() if seen is None else seen
    data = path.read_bytes()
    h = hashlib.sha256(data)
    for name in _INCLUDE.findall(data):
        child = (path.parent / name.decode()).resolve()
        if child not in seen and child.exists():
            seen.add(child)
            h.update(scene_digest(child, seen).encode())
    return h.hexdigest()


def code_digest(path: Path) -> str:
    """Hash of the code that turns the file into a scene: the classic BSDF
    (XML may use it), and for other renderers' files the readers too, so
    that a changed mapping renders the reference anew."""
    package = Path(__file__).resolve().parent
    files = [package / "classic.py"]
    if path.suffix.lower() != ".xml":
        files += sorted((package / "scenes").glob("*.py"))
    h = hashlib.sha256()
    for file in files:
        h.update(file.read_bytes())
    return h.hexdigest()


def load_scene_file(path: Path, params: dict | None = None) -> mi.Scene:
    """A scene file with XML parameters (Mitsuba XML) or without (the other
    formats ``timebound.load`` reads)."""
    from .api import load
    if path.suffix.lower() == ".xml":
        return mi.load_file(str(path), **{k: str(v) for k, v in (params or {}).items()})
    if params:
        raise ValueError(f"{path}: parameters {sorted(params)} apply to Mitsuba XML only")
    return load(path)


def reference(scene_path, spp: int = 1024, max_depth: int | None = None, seed: int = 0x5eed,
              params: dict | None = None, cache: bool = True):
    """The converged image of a scene file (H x W x 3 float32) and its
    metadata (a dict: spp, max_depth, noise_relmse, key). ``params`` are the
    XML parameters (``res``, ``spp`` ...), as for ``mi.load_file``."""
    from .api import scene_options
    path = Path(scene_path).resolve()
    params = {k: str(v) for k, v in (params or {}).items()}
    scene = load_scene_file(path, params)
    if max_depth is None:
        max_depth = scene_options(scene).get("max_depth", -1)
    settings = {"spp": spp, "max_depth": max_depth, "seed": seed, "params": params,
                "mitsuba": mi.__version__, "variant": mi.variant()}
    key = hashlib.sha256((scene_digest(path) + code_digest(path)
                          + json.dumps(settings, sort_keys=True)).encode()).hexdigest()[:24]
    image_file = cache_dir() / f"{path.stem}-{key}.npy"
    meta_file = image_file.with_suffix(".json")
    if cache and image_file.exists() and meta_file.exists():
        return np.load(image_file), json.loads(meta_file.read_text())
    integrator = mi.load_dict({"type": "path", "max_depth": max_depth})
    halves = [np.array(mi.render(scene, integrator=integrator, spp=max(1, spp // 2),
                                 seed=seed + i), dtype=np.float32)[..., :3] for i in (0, 1)]
    image = 0.5 * (halves[0] + halves[1])
    meta = dict(settings, key=key, scene=str(path),
                noise_relmse=0.25 * metrics.relmse(halves[0], halves[1]))
    if cache:
        image_file.parent.mkdir(parents=True, exist_ok=True)
        tmp = image_file.with_suffix(".tmp.npy")
        np.save(tmp, image)
        os.replace(tmp, image_file)  # never a half-written reference
        meta_file.write_text(json.dumps(meta, indent=2))
    return image, meta
