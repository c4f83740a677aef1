"""Errors raised by the scene readers."""

from __future__ import annotations

import os


class SceneFormatError(ValueError):
    """A scene file that cannot be read as its format says.

    The message always has the compiler-style form ``file:line: what was
    expected``, for example::

        scene.nff:12: expected 4 numbers after 's' (center x y z, radius), got 'abc'

    so that an editor or a terminal can jump to the spot. The parts are also
    kept as attributes (``path``, ``line``, ``reason``) for callers that want
    to format the error themselves.
    """

    def __init__(self, path: str | os.PathLike, line: int, reason: str):
        self.path = os.fspath(path)
        self.line = int(line)
        self.reason = reason
        super().__init__(f"{self.path}:{self.line}: {reason}")

    def __reduce__(self):
        # Keep the three-argument constructor working through pickling
        # (multiprocessing, pytest-xdist): ValueError pickles its args only.
        return type(self), (self.path, self.line, self.reason)
