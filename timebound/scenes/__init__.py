"""Scene readers: files of other renderers' formats as Mitsuba scene dicts.

``to_dict(path)`` picks the reader by the file's suffix: ``.nff`` (Eric
Haines' Neutral File Format), ``.dat`` (Tachyon's scene language) or ``.ac``
(AC3D models). Readers raise
:class:`SceneFormatError` (a ``ValueError``) naming the file, the line and
what was expected.
"""

from __future__ import annotations

import os
from pathlib import Path

from .ac3d import Ac3dInfo, read_ac3d, read_ac3d_with_info
from .errors import SceneFormatError
from .nff import NffInfo, material_to_bsdf, read_nff, read_nff_with_info
from .tachyon import TachyonInfo, read_tachyon, read_tachyon_with_info

#: Suffix (lower case) -> reader returning (Mitsuba scene dict, info).
READERS = {".nff": read_nff_with_info, ".dat": read_tachyon_with_info,
           ".ac": read_ac3d_with_info}


def to_dict_with_info(path: str | os.PathLike, **options):
    """The Mitsuba scene dict of a scene file, chosen by its suffix
    (case-insensitive), and what the reader learnt that the dict cannot hold
    (background, ray depth, counts). ``options`` go to the reader (e.g.
    ``cone_segments`` for NFF)."""
    suffix = Path(path).suffix.lower()
    reader = READERS.get(suffix)
    if reader is None:
        raise ValueError(f"{os.fspath(path)}: cannot read scene files with suffix "
                         f"{suffix or '(none)'!r}; accepted suffixes: {', '.join(sorted(READERS))}")
    return reader(path, **options)


def load_scene(path: str | os.PathLike, **options):
    """``(mi.Scene, info)`` for a scene file of another renderer, with a
    ``path`` integrator of the file's ray depth where the dict names none
    (so that ``mi.render`` renders it as the file asks). Built on one
    thread: Mitsuba's parallel build of thousands of small shapes (the
    SPD's spheres) is slower on two cores than a serial one. The opaque
    spheres of each material become one shape
    (:func:`timebound.scenes.spheres.batch_spheres`)."""
    import mitsuba as mi
    from .spheres import batch_spheres
    scene, info = to_dict_with_info(path, **options)
    scene.setdefault("integrator", {"type": "path", "max_depth": getattr(info, "max_depth", -1)})
    batch_spheres(scene)
    return mi.load_dict(scene, parallel=False), info


def to_dict(path: str | os.PathLike, **options) -> dict:
    """The Mitsuba scene dict of a scene file (see :func:`to_dict_with_info`)."""
    return to_dict_with_info(path, **options)[0]


__all__ = ["to_dict", "to_dict_with_info", "load_scene", "read_nff", "read_nff_with_info", "NffInfo", "SceneFormatError",
           "material_to_bsdf", "READERS", "read_tachyon", "read_tachyon_with_info",
           "TachyonInfo", "read_ac3d", "read_ac3d_with_info", "Ac3dInfo"]
