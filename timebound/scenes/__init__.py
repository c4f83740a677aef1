"""Scene readers: files of other renderers' formats as Mitsuba scene dicts.

``to_dict(path)`` picks the reader by the file's suffix (only ``.nff``, Eric
Haines' Neutral File Format, for now). Readers raise
:class:`SceneFormatError` (a ``ValueError``) naming the file, the line and
what was expected.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import SceneFormatError
from .nff import NffInfo, material_to_bsdf, read_nff, read_nff_with_info

#: Suffix (lower case) -> reader returning a Mitsuba scene dict.
READERS = {".nff": read_nff}


def to_dict(path: str | os.PathLike, **options) -> dict:
    """The Mitsuba scene dict of a scene file, chosen by its suffix
    (case-insensitive). ``options`` go to the reader (e.g. ``cone_segments``
    for NFF)."""
    suffix = Path(path).suffix.lower()
    reader = READERS.get(suffix)
    if reader is None:
        raise ValueError(f"{os.fspath(path)}: cannot read scene files with suffix "
                         f"{suffix or '(none)'!r}; accepted suffixes: {', '.join(sorted(READERS))}")
    return reader(path, **options)


__all__ = ["to_dict", "read_nff", "read_nff_with_info", "NffInfo", "SceneFormatError",
           "material_to_bsdf", "READERS"]
