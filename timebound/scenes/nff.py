"""Reader for NFF, the Neutral File Format of Eric Haines' Standard Procedural
Databases (SPD), producing a Mitsuba 3 scene dict.

``read_nff(path)`` returns a dict that ``mi.load_dict`` accepts;
``read_nff_with_info(path)`` also returns an :class:`NffInfo` with what the
dict cannot carry (the background colour) and what the reader did (primitive
counts, degenerate primitives dropped).

How each directive maps (the format is that of Eric Haines' NFF specification):

* ``v``  -> a ``perspective`` sensor (:func:`view_to_sensor`).
* ``b``  -> :attr:`NffInfo.background` only. In the SPD the background is what
  rays that miss everything return; a ``constant`` emitter would also *light*
  the scene, which the SPD does not do.
* ``l``  -> a ``classic_light`` (no falloff, as the SPD's; :func:`light_share`),
  or with ``portable=True`` a ``point`` emitter (:func:`light_intensity`).
* ``f``  -> the BSDF of the following primitives (:func:`material_to_bsdf`).
* ``s``  -> one ``sphere`` shape each.
* ``c``, ``p``, ``pp`` -> triangles. All triangles of one material (equal
  ``f`` values, wherever in the file) go into ONE in-memory ``mi.Mesh``, so
  that scenes of thousands of polygons stay cheap to load and to trace.
  Cones are tessellated with smooth vertex normals, polygons are
  triangulated by ear clipping in their plane, ``pp`` keeps its normals.

Parsing is a token stream (numbers may run over lines: ``c`` comes on one
line or three, polygon vertices on the lines after the count), every token
remembers its line, and any error raises :class:`SceneFormatError` with
``file:line: what was expected``. The whole file is parsed and its geometry
built before any Mitsuba object is made, so a bad file returns nothing.
Degenerate primitives (no area) are dropped, counted, and reported by one
``warnings.warn`` per file; they never reach Mitsuba.

The dict holds live Mitsuba objects (the meshes and the BSDFs they share),
made for the variant that is active when the file is read.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field

import mitsuba as mi
import numpy as np

from .. import classic
from .errors import SceneFormatError

#: The material of primitives that come before any ``f`` (the SPD always
#: writes one; NFF-SPEC.md suggests a white, purely diffuse surface).
DEFAULT_MATERIAL = (1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0)
#: Facets around a cone or cylinder. With smooth normals 32 is visually
#: round at 512x512 and keeps rings-std (4200 cylinders) near 270k triangles.
CONE_SEGMENTS = 32
#: Samples per pixel of the sensor's sampler.
SAMPLE_COUNT = 16
#: Largest film width or height a file may ask for (Mitsuba rejects sizes
#: beyond 32 bits, and far smaller films already exhaust memory).
MAX_RESOLUTION = 65536
#: A triangle, polygon or cone whose area is below this fraction of its size
#: squared (a sine of about 1e-10) counts as having no area.
_THIN = 1e-10

_DIRECTIVES = ("b", "c", "f", "l", "p", "pp", "s", "v")
_PRIMITIVES = ("s", "c", "p", "pp")


@dataclass(frozen=True)
class NffInfo:
    """What a scene dict cannot hold, and what the reader did."""

    path: str
    #: ``b`` colour (black without one): what camera rays that miss should
    #: see. Not an emitter; composite it yourself if you want it.
    background: tuple[float, float, float]
    #: Directives read: primitives ('s', 'c', 'p', 'pp') and 'l', 'f'.
    counts: dict[str, int]
    #: Degenerate primitives dropped, in all and per directive.
    dropped: int
    dropped_by_kind: dict[str, int] = field(default_factory=dict)
    #: Triangles in all the meshes, and the number of meshes (materials).
    triangles: int = 0
    meshes: int = 0

    @property
    def primitives(self) -> int:
        """Primitives in the file (s + c + p + pp), dropped ones included."""
        return sum(self.counts.get(k, 0) for k in _PRIMITIVES)


# --------------------------------------------------------------------------
# Tokens
# --------------------------------------------------------------------------

class _Tokens:
    """The file as whitespace-separated tokens, each with its line number.

    ``#`` comments are cut before splitting. Lines are split on ``\\n`` only
    (``str.splitlines`` would also split on form feeds and on bytes that a
    latin-1 decode of a UTF-8 comment produces, and shift the line numbers).
    """

    def __init__(self, path: str, text: str):
        self.path = path
        tokens: list[str] = []
        lines: list[int] = []
        text = text.replace("\r\n", "\n").replace("\r", "\n")   # DOS and old Mac files
        for number, raw in enumerate(text.split("\n"), 1):
            cut = raw.find("#")
            words = (raw if cut < 0 else raw[:cut]).split()
            if words:
                tokens += words
                lines += [number] * len(words)
        self.tokens, self.lines = tokens, lines
        self.pos = 0
        # Python's float() accepts '1_000'; NFF does not. Checking every
        # token for '_' costs time, so only do it where the file has one.
        self._strict = "_" in text

    # -- position ---------------------------------------------------------
    def at_end(self) -> bool:
        return self.pos >= len(self.tokens)

    def peek(self) -> str | None:
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def line_of(self, index: int) -> int:
        """Line of token ``index``; past the end, the last line with a token."""
        if index < len(self.lines):
            return self.lines[index]
        return self.lines[-1] if self.lines else 1

    def error(self, index: int, reason: str) -> SceneFormatError:
        return SceneFormatError(self.path, self.line_of(index), reason)

    def take(self) -> tuple[str, int]:
        """The next token and its line (the caller checks ``at_end``)."""
        index = self.pos
        self.pos += 1
        return self.tokens[index], self.lines[index]

    # -- numbers ----------------------------------------------------------
    def is_number(self, token: str) -> bool:
        try:
            value = float(token)
        except ValueError:
            return False
        return math.isfinite(value) and not (self._strict and "_" in token)

    def numbers(self, count: int, expected: str) -> list[float]:
        """The next ``count`` tokens as finite floats. ``expected`` says what
        they are, for the error message ("4 numbers after 's' (...)")."""
        start = self.pos
        chunk = self.tokens[start:start + count]
        try:
            values = list(map(float, chunk))
        except ValueError:
            values = None
        if (values is None or len(values) < count or not all(map(math.isfinite, values))
                or (self._strict and any("_" in t for t in chunk))):
            raise self._number_error(start, count, expected)
        self.pos = start + count
        return values

    def integer(self, expected: str, minimum: int) -> int:
        """The next token as an integer >= ``minimum`` (a vertex count)."""
        index = self.pos
        if index >= len(self.tokens):
            raise self.error(index, f"expected {expected}, got the end of the file")
        token = self.tokens[index]
        value = float(token) if self.is_number(token) else None
        if value is None or not value.is_integer() or value < minimum:
            if self.starts_directive(index):
                raise self.error(index - 1, f"expected {expected}, got the next directive "
                                            f"{token!r} on line {self.lines[index]}")
            raise self.error(index, f"expected {expected}, got {token!r}")
        self.pos += 1
        return int(value)

    def starts_directive(self, index: int) -> bool:
        """Is token ``index`` a keyword at the start of its line (so the
        numbers before it simply ran out)?"""
        return (self.tokens[index] in _DIRECTIVES
                and (index == 0 or self.lines[index - 1] != self.lines[index]))

    def _number_error(self, start: int, count: int, expected: str) -> SceneFormatError:
        """Find the first bad token of a run and say what is wrong with it.

        A run that stops at the next directive or at the end of the file is
        reported on the line where the numbers stopped, not on the line of
        whatever follows."""
        for index in range(start, start + count):
            got = index - start
            if index >= len(self.tokens):
                return self.error(index, f"expected {expected}, got {got} before the end of "
                                         "the file")
            token = self.tokens[index]
            if self.is_number(token):
                continue
            if self.starts_directive(index):
                return self.error(max(index - 1, 0), f"expected {expected}, got {got} before "
                                                     f"{token!r} on line {self.lines[index]}")
            try:
                finite = math.isfinite(float(token))
            except ValueError:
                finite = True
            note = "" if finite else " (numbers must be finite)"
            return self.error(index, f"expected {expected}, got {token!r}{note}")
        raise AssertionError("no bad token in the run")  # pragma: no cover


# --------------------------------------------------------------------------
# Parser
# --------------------------------------------------------------------------

@dataclass
class _View:
    line: int
    eye: tuple = ()
    target: tuple = ()
    up: tuple = ()
    angle: float = 0.0
    hither: float = 0.0
    width: int = 0
    height: int = 0


class _Bucket:
    """Everything of one material, as flat float lists (made into arrays
    once, after parsing, so that the per-primitive work is a list extend)."""

    def __init__(self, material: tuple):
        self.material = material
        self.spheres: list[float] = []   # 4 per sphere
        self.cones: list[float] = []     # 8 per cone
        self.polygons: dict[tuple[int, bool], list[float]] = {}  # (n, has normals) -> floats


#: Entries of the view block: name -> (how many numbers, what they are).
_VIEW_ENTRIES = {
    "from": (3, "eye position x y z"),
    "at": (3, "look-at point x y z"),
    "up": (3, "up direction x y z"),
    "angle": (1, "field of view in degrees"),
    "hither": (1, "near clipping distance"),
    "resolution": (2, "width height in pixels"),
}


class _Parser:
    """Reads the directives of one file into plain Python state."""

    def __init__(self, path: str, text: str):
        self.path = path
        self.tokens = _Tokens(path, text)
        self.view: _View | None = None
        self.background = (0.0, 0.0, 0.0)
        self.lights: list[tuple[tuple, tuple]] = []   # (position, colour)
        self.material = DEFAULT_MATERIAL
        self.buckets: dict[tuple, _Bucket] = {}
        self.counts = {k: 0 for k in ("s", "c", "p", "pp", "l", "f")}

    def parse(self) -> "_Parser":
        handlers = {"v": self._view, "b": self._background, "l": self._light, "f": self._fill,
                    "c": self._cone, "s": self._sphere, "p": self._polygon, "pp": self._patch}
        tokens = self.tokens
        while not tokens.at_end():
            keyword, line = tokens.take()
            handler = handlers.get(keyword)
            if handler is None:
                raise tokens.error(tokens.pos - 1, "expected a directive (one of "
                                   f"{', '.join(_DIRECTIVES)}), got {keyword!r}")
            handler(line)
        if self.view is None:
            raise tokens.error(len(tokens.tokens), "expected a 'v' view block; the file has none")
        return self

    def _bucket(self) -> _Bucket:
        bucket = self.buckets.get(self.material)
        if bucket is None:
            bucket = self.buckets[self.material] = _Bucket(self.material)
        return bucket

    # -- directives -------------------------------------------------------
    def _view(self, line: int) -> None:
        if self.view is not None:
            raise SceneFormatError(self.path, line, "expected one 'v' view block, got a second one "
                                                    f"(the first is on line {self.view.line})")
        view = _View(line)
        entries: dict[str, tuple[list[float], int]] = {}
        tokens = self.tokens
        while len(entries) < len(_VIEW_ENTRIES):
            missing = [name for name in _VIEW_ENTRIES if name not in entries]
            wanted = " or ".join(repr(n) for n in missing)
            index = tokens.pos
            if tokens.at_end():
                raise tokens.error(index, f"expected {wanted} in the 'v' view block (line {line}), "
                                          "got the end of the file")
            name = tokens.peek()
            if name not in missing:
                if tokens.starts_directive(index) and index > 0:
                    raise tokens.error(index - 1, f"expected {wanted} in the 'v' view block "
                                                  f"(line {line}), got {name!r} on line "
                                                  f"{tokens.lines[index]}")
                raise tokens.error(index, f"expected {wanted} in the 'v' view block (line {line}), "
                                          f"got {name!r}")
            _, entry_line = tokens.take()
            count, what = _VIEW_ENTRIES[name]
            noun = "number" if count == 1 else "numbers"
            entries[name] = (tokens.numbers(count, f"{count} {noun} after {name!r} ({what})"),
                             entry_line)
        self.view = _checked_view(self.path, view, entries)

    def _background(self, line: int) -> None:
        self.background = tuple(self.tokens.numbers(3, "3 numbers after 'b' (colour r g b)"))

    def _light(self, line: int) -> None:
        tokens = self.tokens
        position = tuple(tokens.numbers(3, "3 numbers after 'l' (position x y z)"))
        colour = (1.0, 1.0, 1.0)
        nxt = tokens.peek()
        if nxt is not None and tokens.is_number(nxt):   # the optional colour
            colour = tuple(tokens.numbers(3, "3 more numbers after 'l x y z' (colour r g b)"))
        self.lights.append((position, colour))
        self.counts["l"] += 1

    def _fill(self, line: int) -> None:
        values = tuple(self.tokens.numbers(
            8, "8 numbers after 'f' (r g b Kd Ks Shine T index_of_refraction)"))
        t, ior = values[6], values[7]
        if t > 0 and ior <= 0:
            raise SceneFormatError(self.path, line,
                                   "expected a positive index_of_refraction for a transmitting "
                                   f"material (T = {t:g}), got {ior:g}")
        self.material = values
        self.counts["f"] += 1

    def _sphere(self, line: int) -> None:
        self._bucket().spheres += self.tokens.numbers(
            4, "4 numbers after 's' (center x y z, radius)")
        self.counts["s"] += 1

    def _cone(self, line: int) -> None:
        self._bucket().cones += self.tokens.numbers(
            8, "8 numbers after 'c' (base x y z, base radius, apex x y z, apex radius)")
        self.counts["c"] += 1

    def _polygon(self, line: int, keyword: str = "p", per_vertex: int = 3,
                 what: str = "x y z") -> None:
        tokens = self.tokens
        n = tokens.integer(f"a vertex count of at least 3 after {keyword!r} (a polygon needs 3 "
                           "or more vertices)", minimum=3)
        values = tokens.numbers(per_vertex * n, f"{per_vertex * n} numbers after '{keyword} {n}' "
                                                f"({n} vertices, {what} each)")
        self._bucket().polygons.setdefault((n, per_vertex == 6), []).extend(values)
        self.counts[keyword] += 1

    def _patch(self, line: int) -> None:
        self._polygon(line, "pp", 6, "x y z nx ny nz")


def _checked_view(path: str, view: _View, entries: dict) -> _View:
    """Fill ``view`` from the parsed entries, rejecting values that no
    camera can use (each error names the entry's own line)."""
    def fail(name, reason):
        return SceneFormatError(path, entries[name][1], reason)

    view.eye, view.target, view.up = (tuple(entries[k][0]) for k in ("from", "at", "up"))
    (view.angle,), (view.hither,) = entries["angle"][0], entries["hither"][0]
    width, height = entries["resolution"][0]
    if not 0 < view.angle < 180:
        raise fail("angle", f"expected an angle between 0 and 180 degrees, got {view.angle:g}")
    if view.hither < 0:
        raise fail("hither", f"expected a hither distance >= 0, got {view.hither:g}")
    if not (width.is_integer() and height.is_integer() and 1 <= width <= MAX_RESOLUTION
            and 1 <= height <= MAX_RESOLUTION):
        raise fail("resolution", f"expected 2 positive integers up to {MAX_RESOLUTION} after "
                                 f"'resolution' (width height), got {width:g} {height:g}")
    view.width, view.height = int(width), int(height)
    direction = np.subtract(view.target, view.eye)
    if not np.any(direction):
        raise fail("at", "expected an 'at' point different from 'from'")
    up = np.asarray(view.up)
    cross = np.linalg.norm(np.cross(direction, up))
    if not cross > 1e-9 * np.linalg.norm(direction) * np.linalg.norm(up):
        raise fail("up", "expected an 'up' direction that is not parallel to 'at' - 'from'")
    return view


# --------------------------------------------------------------------------
# Geometry (numpy, float64)
# --------------------------------------------------------------------------

@dataclass
class _Piece:
    """Triangles with their own vertices; ``normals`` None means flat."""
    positions: np.ndarray          # (V, 3)
    faces: np.ndarray              # (F, 3) into positions
    normals: np.ndarray | None     # (V, 3) unit, or None
    flat_normals: np.ndarray       # (V, 3) unit geometric normals (used if a mesh is smooth)


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``v`` normalised, and their lengths (zero rows stay zero)."""
    length = np.linalg.norm(v, axis=-1)
    return v / np.where(length > 0, length, 1.0)[..., None], length


def polygon_pieces(flat: list[float], n: int, has_normals: bool) -> tuple[_Piece | None, int]:
    """Triangulate all ``n``-vertex polygons of one material at once.

    Returns the piece and the number of polygons dropped for having no area.
    The plane of each polygon comes from Newell's normal (exact for any
    planar polygon, concave included, and it keeps the file's winding);
    triangles keep the winding of the polygon, so the front side stays the
    side from which the vertices run counter-clockwise.
    """
    data = np.asarray(flat, dtype=np.float64).reshape(-1, n, 6 if has_normals else 3)
    verts = data[..., :3]
    centred = verts - verts.mean(axis=1, keepdims=True)
    newell = np.cross(centred, np.roll(centred, -1, axis=1)).sum(axis=1)   # 2 * area * normal
    unit_normal, twice_area = _unit(newell)
    size = np.ptp(verts, axis=1).max(axis=1)
    keep = twice_area > _THIN * size ** 2
    dropped = int(np.count_nonzero(~keep))
    if not keep.any():
        return None, dropped
    data, verts, newell, unit_normal = data[keep], verts[keep], newell[keep], unit_normal[keep]
    positions = verts.reshape(-1, 3)
    faces = _triangulate(verts, newell)
    if n > 3:
        faces = _drop_flat_faces(positions, faces)
    flat_normals = np.repeat(unit_normal, n, axis=0)
    normals = None
    if has_normals:
        normals, length = _unit(data[..., 3:].reshape(-1, 3))
        zero = length == 0                      # no usable normal given: use the plane's
        normals[zero] = flat_normals[zero]
    return _Piece(positions, faces, normals, flat_normals), dropped


def _triangulate(verts: np.ndarray, newell: np.ndarray) -> np.ndarray:
    """Faces (into ``verts.reshape(-1, 3)``) for polygons (k, n, 3) with
    non-zero ``newell`` normals: a fan for convex polygons (all of them when
    n == 3), ear clipping in the polygon's plane for the concave ones."""
    k, n, _ = verts.shape
    base = (np.arange(k) * n)[:, None, None]
    fan = np.stack([np.zeros(n - 2, int), np.arange(1, n - 1), np.arange(2, n)], axis=1)
    if n == 3:
        return (base + fan).reshape(-1, 3)
    xy = _project(verts, newell)
    e_in = xy - np.roll(xy, 1, axis=1)
    e_out = np.roll(xy, -1, axis=1) - xy
    turn = _cross2(e_in, e_out)
    tol = _THIN * np.linalg.norm(e_in, axis=-1) * np.linalg.norm(e_out, axis=-1)
    convex = (turn >= -tol).all(axis=1)
    faces = [(base[convex] + fan).reshape(-1, 3)]
    for p in np.flatnonzero(~convex):
        faces.append(p * n + ear_clip(xy[p]))
    return np.concatenate(faces)


def _drop_flat_faces(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces without the zero-area triangles that a fan or ear clipping
    makes from collinear vertices of an otherwise good polygon (these are
    not dropped primitives, just triangles with nothing to hit)."""
    a, b, c = positions[faces[:, 0]], positions[faces[:, 1]], positions[faces[:, 2]]
    twice_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest = np.max([((b - a) ** 2).sum(1), ((c - b) ** 2).sum(1), ((a - c) ** 2).sum(1)], axis=0)
    return faces[twice_area > _THIN * longest]


def _project(verts: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """2D coordinates (k, n, 2) in the plane of the two axes the normal is
    least along, ordered so that the polygon runs counter-clockwise."""
    k = len(verts)
    rows = np.arange(k)
    drop = np.abs(normal).argmax(axis=1)
    u_axis, v_axis = (drop + 1) % 3, (drop + 2) % 3
    backwards = normal[rows, drop] < 0
    u_axis, v_axis = np.where(backwards, v_axis, u_axis), np.where(backwards, u_axis, v_axis)
    return np.stack([verts[rows, :, u_axis], verts[rows, :, v_axis]], axis=-1)


def ear_clip(xy: np.ndarray) -> np.ndarray:
    """Triangles (m, 3) of local indices for a simple counter-clockwise
    polygon ``xy`` (n, 2), possibly concave.

    Each round finds every ear at once (a convex corner whose triangle holds
    no reflex vertex; only reflex vertices can be inside) and clips a set of
    pairwise non-adjacent ones, whose triangles cannot overlap. Large
    polygons (the gears' 144-vertex faces) thus take a few vectorised rounds
    instead of n sequential scans. Collinear and repeated vertices add no
    area and are removed first. If no ear is found (a self-touching input)
    the sharpest convex corner is clipped anyway, so the loop always ends.
    """
    idx = np.arange(len(xy))
    triangles = []
    while len(idx) >= 3:
        p = xy[idx]
        prev, nxt = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
        e_in, e_out = p - prev, nxt - p
        turn = _cross2(e_in, e_out)
        flat = np.abs(turn) <= _THIN * np.linalg.norm(e_in, axis=1) * np.linalg.norm(e_out, axis=1)
        if flat.any():
            idx = idx[~flat]
            continue
        m = len(idx)
        if m == 3:
            if turn[1] > 0:
                triangles.append(idx[None, :])
            break
        candidates = np.flatnonzero(turn > 0)
        if candidates.size == 0:
            break                                   # not counter-clockwise: nothing to fill
        reflex = np.flatnonzero(turn < 0)
        ears = candidates
        if reflex.size:
            a, b, c = (q[candidates][:, None, :] for q in (prev, p, nxt))
            r = p[reflex][None, :, :]
            inside = ((_cross2(b - a, r - a) >= 0) & (_cross2(c - b, r - b) >= 0)
                      & (_cross2(a - c, r - c) >= 0))
            # The ear's own corners (and copies of them, as in keyhole
            # polygons) do not block it.
            inside &= ~((r == a).all(-1) | (r == b).all(-1) | (r == c).all(-1))
            ears = candidates[~inside.any(axis=1)]
            if ears.size == 0:
                ears = candidates[[np.argmax(turn[candidates])]]
        chosen = _non_adjacent(ears, m)
        triangles.append(np.stack([idx[(chosen - 1) % m], idx[chosen], idx[(chosen + 1) % m]], 1))
        idx = np.delete(idx, chosen)
    if not triangles:
        return np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(triangles)


def _non_adjacent(ears: np.ndarray, m: int) -> np.ndarray:
    """A greedy subset of sorted corner indices, no two neighbours on the
    ring of ``m`` corners."""
    chosen = []
    last = -2
    for i in ears.tolist():
        if i - last >= 2:
            chosen.append(i)
            last = i
    if len(chosen) > 1 and chosen[0] == 0 and chosen[-1] == m - 1:
        chosen.pop()
    return np.asarray(chosen, dtype=np.int64)


def cone_piece(flat: list[float], segments: int = CONE_SEGMENTS) -> tuple[_Piece | None, int]:
    """Tessellate open cones/cylinders (base centre, base radius, apex
    centre, apex radius) into ``segments`` facets each, with the smooth
    normals of the true surface. Returns the piece and the number dropped.

    * No end caps, as in NFF.
    * A pointed end (radius 0) gets one triangle per facet, its ring of
      coincident vertices placed at the facets' middle angles so that each
      apex normal belongs to its own facet.
    * Both radii negative means "only the inside is visible": the winding and
      the normals are turned inwards. (With one negative radius the sign is
      ignored.)
    * Degenerate: base and apex at the same point, or both radii zero.
    """
    data = np.asarray(flat, dtype=np.float64).reshape(-1, 8)
    base, apex = data[:, 0:3], data[:, 4:7]
    inward = (data[:, 3] < 0) & (data[:, 7] < 0)
    rb, ra = np.abs(data[:, 3]), np.abs(data[:, 7])
    axis, length = _unit(apex - base)
    size = np.maximum(length, np.maximum(rb, ra))
    keep = (length > _THIN * size) & (np.maximum(rb, ra) > _THIN * size)
    dropped = int(np.count_nonzero(~keep))
    if not keep.any():
        return None, dropped
    base, apex, axis, length, rb, ra, inward, size = (
        x[keep] for x in (base, apex, axis, length, rb, ra, inward, size))
    rb = np.where(rb > _THIN * size, rb, 0.0)
    ra = np.where(ra > _THIN * size, ra, 0.0)
    k, s = len(base), segments

    helper = np.where((np.abs(axis[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    u, _ = _unit(np.cross(axis, helper))
    v = np.cross(axis, u)                                     # u x v = axis

    def ring(centre, radius, pointed):
        angle = 2 * np.pi * np.arange(s)[None, :] / s + np.where(pointed, np.pi / s, 0.0)[:, None]
        radial = np.cos(angle)[..., None] * u[:, None, :] + np.sin(angle)[..., None] * v[:, None, :]
        position = centre[:, None, :] + radius[:, None, None] * radial
        # Normal of the surface B + t*(A - B) + r(t)*radial: h*radial + (rb - ra)*axis.
        slope = (rb - ra)[:, None, None] * axis[:, None, :]
        normal, _ = _unit(length[:, None, None] * radial + slope)
        return position, normal

    pos_b, nrm_b = ring(base, rb, rb == 0)
    pos_a, nrm_a = ring(apex, ra, ra == 0)
    positions = np.concatenate([pos_b, pos_a], axis=1)       # (k, 2s, 3): base ring, apex ring
    normals = np.concatenate([nrm_b, nrm_a], axis=1)

    j = np.arange(s)
    j1 = (j + 1) % s
    lower = np.stack([j, j1, s + j1], axis=1)                # b_j, b_j+1, a_j+1
    upper = np.stack([j, s + j1, s + j], axis=1)             # b_j, a_j+1, a_j
    to_apex = np.stack([j, j1, s + j], axis=1)               # pointed apex: b_j, b_j+1, apex
    offset = (np.arange(k) * 2 * s)[:, None, None]
    pointed_apex, pointed_base = ra == 0, rb == 0
    full = ~pointed_apex & ~pointed_base
    faces = np.concatenate([
        (offset[full] + np.concatenate([lower, upper])).reshape(-1, 3),
        (offset[pointed_apex] + to_apex).reshape(-1, 3),
        (offset[pointed_base] + upper).reshape(-1, 3),
    ])
    flip_vertices = np.repeat(inward, 2 * s)
    normals = normals.reshape(-1, 3)
    normals[flip_vertices] *= -1
    flip_faces = flip_vertices[faces[:, 0]]
    faces[flip_faces] = faces[flip_faces][:, [0, 2, 1]]
    return _Piece(positions.reshape(-1, 3), faces, normals, normals), dropped


def sphere_rows(flat: list[float]) -> tuple[np.ndarray, int]:
    """Spheres (k, 4) that have a radius; the number dropped. A radius below
    float32's resolution of the centre's coordinates is no sphere at all."""
    data = np.asarray(flat, dtype=np.float64).reshape(-1, 4)
    radius = np.abs(data[:, 3])
    keep = (radius > 0) & (radius > 2.0 ** -24 * np.abs(data[:, :3]).max(axis=1))
    return data[keep], int(np.count_nonzero(~keep))


def _merge(pieces: list[_Piece]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One vertex/face/normal set from pieces. If any piece is smooth the
    mesh gets vertex normals, and flat pieces contribute their geometric
    normals (their vertices are not shared across faces of different planes,
    so that is exactly flat shading)."""
    smooth = any(p.normals is not None for p in pieces)
    offsets = np.cumsum([0] + [len(p.positions) for p in pieces])
    positions = np.concatenate([p.positions for p in pieces])
    faces = np.concatenate([p.faces + o for p, o in zip(pieces, offsets)])
    normals = None
    if smooth:
        normals = np.concatenate([p.normals if p.normals is not None else p.flat_normals
                                  for p in pieces])
    return positions, faces, normals


# --------------------------------------------------------------------------
# Mitsuba mapping
# --------------------------------------------------------------------------

def material_to_bsdf(color, kd: float, ks: float, shine: float, t: float, ior: float,
                     portable: bool = False) -> dict:
    """A Mitsuba BSDF dict for an NFF ``f`` material.

    The SPD shading model (NFF-SPEC.md section 5) is a *sum* of terms:
    ``Kd*C*diffuse + Ks*(Phong highlight + mirror ray) + T*refracted ray``.
    By default it is timebound's ``classic`` BSDF (:mod:`timebound.classic`)
    with exactly these terms: diffuse reflectance ``Kd*C`` (C clamped to
    0..1), a white Phong highlight of weight ``Ks`` and exponent ``Shine``
    (at least 1), a white mirror of weight ``Ks`` and transmission ``T``
    refracted by ``ior`` (relative to air). With ``W = Kd + Ks + T +
    2 Ks / (Shine + 1)`` (the last term the most the highlight reflects;
    negative weights read as 0) above 1, every weight, the highlight's too,
    is divided by ``W``, so that no surface reflects more than it receives:
    otherwise energy grows from bounce to bounce (the SPD teapot's floor,
    Kd = Ks = 0.5, would reflect up to 1.17) and a path tracer's estimate
    has no finite variance.

    ``portable=True`` builds it from Mitsuba's own plugins instead, for files
    that Mitsuba must render without timebound (:func:`portable_bsdf`).
    """
    if portable:
        return portable_bsdf(color, kd, ks, t, ior)
    kd, ks, t = (max(float(x), 0.0) for x in (kd, ks, t))
    exponent = max(float(shine), 1.0)
    scale = 1.0 / max(1.0, kd + ks + t + classic.highlight_albedo(ks, exponent))
    colour = [min(max(float(c), 0.0), 1.0) * kd * scale for c in color]
    bsdf = {"type": "classic", "diffuse_reflectance": {"type": "rgb", "value": colour}}
    if ks > 0:
        bsdf.update(highlight_reflectance=ks * scale, exponent=exponent,
                    specular_reflectance=ks * scale)
    if t > 0:
        if not ior > 0:
            raise ValueError(f"a transmitting material (T = {t:g}) needs a positive index of "
                             f"refraction, got {ior!r}")
        bsdf.update(specular_transmittance=t * scale, ior=float(ior))
    return bsdf


def portable_bsdf(color, kd: float, ks: float, t: float, ior: float) -> dict:
    """An NFF material from Mitsuba's standard plugins only.

    Each term of the SPD model is one lobe:

    * diffuse: ``diffuse`` with reflectance ``C`` (clamped to 0..1),
    * mirror: ``conductor`` with ``material = "none"`` (a perfect mirror),
      untinted, as the SPD mirror ray is,
    * transmission (only when T > 0): ``dielectric`` with ``int_ior = ior``
      and ``ext_ior = 1`` (NFF's ior is relative to air), and
      ``specular_reflectance = 0`` because reflection is the mirror lobe's
      job (Ks), as in the SPD; its transmission keeps Fresnel's (1 - F)
      factor and total internal reflection leaves nothing, like the SPD.

    ``blendbsdf`` mixes convexly, so the weights ``w = (Kd, Ks, T)``
    (negative ones read as 0) become blend weights ``w_i / W`` with
    ``W = Kd + Ks + T``, and every lobe's albedo is scaled by ``min(1, W)``.
    The effective weight of each term is therefore exactly ``w_i`` while
    ``W <= 1``; above 1 the weights are normalised to sum to 1, so the
    surface never reflects more energy than it receives. Zero-weight lobes are
    left out (no blend at all for a single lobe).

    The reflective lobes are wrapped in ``twosided``: NFF-SPEC section 4 says
    treating every primitive as two-sided is always safe, the teapot needs it,
    and transmitters are two-sided by definition. (``twosided`` cannot hold a
    transmitting BSDF, and the dielectric is two-sided by itself.)

    Not representable: the Phong highlight (``Shine``) has no counterpart in
    these plugins; a delta mirror never reflects a point light, so surfaces
    with Ks > 0 show no highlight. The transmission keeps Fresnel's factor,
    which the classic model has not.
    """
    kd, ks, t = (max(float(x), 0.0) for x in (kd, ks, t))
    total = kd + ks + t
    if total == 0:
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}}
    scale = min(1.0, total)
    colour = [min(max(float(c), 0.0), 1.0) * scale for c in color]
    reflective = []
    if kd > 0:
        reflective.append((kd, {"type": "diffuse",
                                "reflectance": {"type": "rgb", "value": colour}}))
    if ks > 0:
        reflective.append((ks, {"type": "conductor", "material": "none",
                                "specular_reflectance": {"type": "rgb", "value": [scale] * 3}}))
    parts = []
    if reflective:
        parts.append((sum(w for w, _ in reflective), {"type": "twosided",
                                                      "bsdf": _blend(reflective)}))
    if t > 0:
        if not ior > 0:
            raise ValueError(f"a transmitting material (T = {t:g}) needs a positive index of "
                             f"refraction, got {ior!r}")
        parts.append((t, {"type": "dielectric", "int_ior": float(ior), "ext_ior": 1.0,
                          "specular_reflectance": 0.0, "specular_transmittance": scale}))
    return _blend(parts)


def _blend(parts: list[tuple[float, dict]]) -> dict:
    """Convex mix of (weight, bsdf) parts with weights proportional to the
    given ones; nested ``blendbsdf`` for more than two."""
    if len(parts) == 1:
        return parts[0][1]
    *rest, (w_last, last) = parts
    total = sum(w for w, _ in parts)
    return {"type": "blendbsdf", "weight": w_last / total, "bsdf_0": _blend(rest), "bsdf_1": last}


def light_share(count: int) -> float:
    """The relative intensity of one of ``count`` NFF lights.

    NFF leaves intensity unspecified; the SPD readme gives each of N lights a
    relative intensity ``sqrt(N) / (2N)`` (0.5 for one light, 0.289 each for
    three), chosen so that many lights do not overexpose the scene: the
    total, ``sqrt(N)/2``, grows only with the square root of N. We use that
    choice. The SPD's lights do not fall off with distance: by default a
    ``classic_light`` of irradiance ``pi * share`` (a Kd*C = 1 surface facing
    one light reads 0.5 at any distance, as in the SPD)."""
    return math.sqrt(count) / (2 * count)


def light_intensity(position, target, count: int) -> float:
    """Radiant intensity (W/sr) of a Mitsuba point light standing in for one
    of ``count`` NFF lights (``portable=True``).

    Mitsuba's point light falls off as 1/d^2, and a diffuse surface returns
    reflectance/pi of its irradiance. The intensity
    ``pi * d^2 * light_share(N)``, with ``d`` the
    distance from the light to the view's ``at`` point, therefore gives the
    SPD's brightness at the centre of interest (a Kd*C = 1 surface facing a
    single light reads 0.5 there). Points nearer the light get brighter and
    farther ones darker than in the SPD, which no Mitsuba point light can
    avoid. (If a light sits on the ``at`` point, ``d`` is the view distance.)
    The SPD's ambient term has no counterpart; a path tracer's indirect light
    takes its place.
    """
    d = float(np.linalg.norm(np.subtract(position, target)))
    return math.pi * d * d * light_share(count)


def view_to_sensor(view: _View, far_clip: float) -> dict:
    """A ``perspective`` sensor for an NFF view block.

    * ``fov = angle``. NFF's angle spans the image from edge to edge in both
      directions (pixel aspect 1, square images in all SPD files). Read
      strictly it runs between the centres of the outer pixels, which
      differs by 1/res; the SPD's benchmark rule (eye rays through the pixel
      corners) makes it the full corner-to-corner field, which is what
      Mitsuba's fov is. ``fov_axis = "smaller"``: for a non-square
      resolution the angle covers the shorter side, so the whole square NFF
      view stays in the picture.
    * ``to_world = look_at(from, at, up)``. Mitsuba orthogonalises ``up``
      (NFF allows any non-parallel up). Its camera frame has x to the left
      and the image's right is then ``(at - from) x up``, which is the
      right-handed frame NFF-SPEC 3.1 describes, so the image is not mirrored.
    * ``near_clip = hither``; Mitsuba needs a positive value, so ``hither 0``
      (lattice), or one below float32's smallest normal number, becomes 1e-4
      of the view distance.
    """
    distance = float(np.linalg.norm(np.subtract(view.target, view.eye)))
    # A hither that float32 (Mitsuba's near_clip) cannot tell from 0 is 0.
    near = view.hither if view.hither >= np.finfo(np.float32).tiny else 1e-4 * distance
    near, far = clip_range(near, far_clip)
    return {
        "type": "perspective",
        "fov": float(view.angle),
        "fov_axis": "smaller",
        "near_clip": near,
        "far_clip": far,
        "to_world": mi.ScalarTransform4f().look_at(origin=list(view.eye), target=list(view.target),
                                                    up=list(view.up)),
        "film": {"type": "hdrfilm", "width": view.width, "height": view.height,
                 "pixel_format": "rgb", "rfilter": {"type": "box"}},
        "sampler": {"type": "independent", "sample_count": SAMPLE_COUNT},
    }


def clip_range(near: float, far: float) -> tuple[float, float]:
    """Clip distances that Mitsuba accepts: finite in float32, far at least
    ten times near. Coordinates near float64's limit (a file may hold them)
    make the distances overflow; they are then the largest float32 allows."""
    largest = float(np.finfo(np.float32).max)
    near = min(near, largest / 10) if math.isfinite(near) else largest / 10
    far = min(far, largest) if math.isfinite(far) else largest
    return float(near), float(max(far, 10 * near))


def _far_clip(view: _View, materials: list) -> float:
    """Twice the distance from the eye to the farthest corner of the
    geometry's bounding box (Mitsuba's default 1e4 could cut big scenes)."""
    lows, highs = [np.asarray(view.target)], [np.asarray(view.target)]
    for _, mesh, spheres in materials:
        if mesh is not None:
            lows.append(mesh[0].min(axis=0))
            highs.append(mesh[0].max(axis=0))
        if len(spheres):
            radius = np.abs(spheres[:, 3:4])
            lows.append((spheres[:, :3] - radius).min(axis=0))
            highs.append((spheres[:, :3] + radius).max(axis=0))
    low, high = np.min(lows, axis=0), np.max(highs, axis=0)
    corners = np.array([[(low, high)[(c >> a) & 1][a] for a in range(3)] for c in range(8)])
    return 2.0 * float(np.linalg.norm(corners - np.asarray(view.eye), axis=1).max())


def _make_mesh(name: str, positions: np.ndarray, faces: np.ndarray,
               normals: np.ndarray | None, bsdf, texcoords: np.ndarray | None = None,
               emitter=None) -> mi.Mesh:
    """An in-memory Mitsuba mesh (one buffer upload instead of a plugin per
    triangle), with vertex normals, texture coordinates and an area emitter
    where given."""
    props = mi.Properties()
    props["bsdf"] = bsdf
    if emitter is not None:
        props["emitter"] = emitter
    mesh = mi.Mesh(name, len(positions), len(faces), props=props,
                   has_vertex_normals=normals is not None,
                   has_vertex_texcoords=texcoords is not None)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(positions, dtype=np.float32).ravel())
    params["faces"] = mi.UInt32(np.ascontiguousarray(faces, dtype=np.uint32).ravel())
    if normals is not None:
        params["vertex_normals"] = mi.Float(np.ascontiguousarray(normals, dtype=np.float32).ravel())
    if texcoords is not None:
        params["vertex_texcoords"] = mi.Float(
            np.ascontiguousarray(texcoords, dtype=np.float32).ravel())
    params.update()
    return mesh


# --------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------

def read_nff(path: str | os.PathLike, **options) -> dict:
    """The Mitsuba scene dict of an NFF file (see :func:`read_nff_with_info`)."""
    return read_nff_with_info(path, **options)[0]


def read_nff_with_info(path: str | os.PathLike, *, cone_segments: int = CONE_SEGMENTS,
                       portable: bool = False, load=mi.load_dict) -> tuple[dict, NffInfo]:
    """``(scene_dict, info)`` for an NFF file; materials are ``classic``
    BSDFs, or Mitsuba's own plugins with ``portable=True``
    (:func:`material_to_bsdf`).
    ``load`` makes each BSDF and emitter from its dict (``mi.load_dict``;
    ``timebound convert`` passes one that remembers the dicts).

    Raises :class:`SceneFormatError` (file:line: what was expected) for a
    file that is not valid NFF, and ``OSError`` if it cannot be read. Warns
    once (``UserWarning``) when degenerate primitives were dropped.
    """
    path = os.fspath(path)
    with open(path, "rb") as f:
        text = f.read().decode("latin-1")   # NFF is ASCII; latin-1 never fails on comments
    parser = _Parser(path, text).parse()
    # All geometry first, in numpy: nothing Mitsuba is made for a bad file.
    materials, dropped = _geometry(parser, cone_segments)
    scene, triangles, meshes = _scene_dict(parser, materials, portable, load)

    total_dropped = sum(dropped.values())
    if total_dropped:
        detail = ", ".join(f"{v} '{k}'" for k, v in dropped.items() if v)
        warnings.warn(f"{path}: dropped {total_dropped} degenerate primitive(s) with no area "
                      f"({detail})", stacklevel=2)
    info = NffInfo(path=path, background=tuple(parser.background), counts=dict(parser.counts),
                   dropped=total_dropped, dropped_by_kind=dropped, triangles=triangles,
                   meshes=meshes)
    return scene, info


def _geometry(parser: _Parser, cone_segments: int) -> tuple[list, dict[str, int]]:
    """Per material: ``(material, (positions, faces, normals) or None,
    spheres (k, 4))``; and the degenerate primitives dropped per directive."""
    dropped = {k: 0 for k in _PRIMITIVES}
    materials = []
    for bucket in parser.buckets.values():
        pieces = []
        for (n, has_normals), flat in bucket.polygons.items():
            piece, lost = polygon_pieces(flat, n, has_normals)
            dropped["pp" if has_normals else "p"] += lost
            pieces.append(piece)
        if bucket.cones:
            piece, lost = cone_piece(bucket.cones, cone_segments)
            dropped["c"] += lost
            pieces.append(piece)
        spheres, lost = sphere_rows(bucket.spheres)
        dropped["s"] += lost
        pieces = [piece for piece in pieces if piece is not None and len(piece.faces)]
        materials.append((bucket.material, _merge(pieces) if pieces else None, spheres))
    return materials, dropped


def _scene_dict(parser: _Parser, materials: list, portable: bool,
                load) -> tuple[dict, int, int]:
    """The Mitsuba scene dict (sensor, lights, one mesh per material, one
    sphere shape per sphere), its triangle count and its mesh count."""
    view = parser.view
    scene = {"type": "scene", "sensor": view_to_sensor(view, _far_clip(view, materials))}
    count = len(parser.lights)
    for i, (position, colour) in enumerate(parser.lights):
        if not portable:
            # The SPD's light: the same irradiance at every distance.
            power = math.pi * light_share(count)
            scene[f"light_{i}"] = {"type": "classic_light", "position": list(position),
                                   "irradiance": {"type": "rgb",
                                                  "value": [power * c for c in colour]}}
            continue
        power = light_intensity(position, view.target, count)
        if power == 0:      # a light on the 'at' point: use the view distance
            power = light_intensity(view.eye, view.target, count)
        scene[f"light_{i}"] = {"type": "point", "position": list(position),
                               "intensity": {"type": "rgb", "value": [power * c for c in colour]}}
    triangles = meshes = 0
    for m, (material, mesh, spheres) in enumerate(materials):
        if mesh is None and len(spheres) == 0:
            continue
        # One BSDF object per material, shared by its mesh and its spheres.
        bsdf = load(material_to_bsdf(material[0:3], *material[3:8], portable=portable))
        if mesh is not None:
            scene[f"mesh_{m}"] = _make_mesh(f"mesh_{m}", *mesh, bsdf)
            triangles += len(mesh[1])
            meshes += 1
        for i, (x, y, z, r) in enumerate(spheres.tolist()):
            scene[f"sphere_{m}_{i}"] = {"type": "sphere", "center": [x, y, z], "radius": abs(r),
                                        "flip_normals": r < 0, "bsdf": bsdf}
    return scene, triangles, meshes
