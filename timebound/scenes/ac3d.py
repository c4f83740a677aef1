"""Reader for AC3D model files (``.ac``, the text format of the AC3D modeller,
header ``AC3Db``), producing a Mitsuba 3 scene dict.

``read_ac3d(path)`` returns a dict that ``mi.load_dict`` accepts;
``read_ac3d_with_info(path)`` also returns an :class:`Ac3dInfo` with what the
reader did (objects, surfaces and triangles read, degenerate polygons
dropped, the camera and lights it made up, what was ignored).

Conventions are those of the NFF and Tachyon readers, whose helpers this
module imports: polygon triangulation (``nff.polygon_pieces``: Newell's
plane, ear clipping for concave polygons, the file's winding kept),
``nff._merge``, in-memory meshes (``nff._make_mesh``), the BSDF lobes
(``tachyon.portable_bsdf``, itself built on ``nff.portable_bsdf``).
The whole file is parsed and its geometry built in numpy before any Mitsuba
object is made, so a bad file returns nothing; errors are
:class:`SceneFormatError` (``file:line: expected ..., got ...``).

How the format maps
-------------------

AC3D is line-oriented: every line starts with a (case-sensitive) keyword
and holds its values; ``numvert``, ``refs`` and ``data`` are followed by
lines of their own. Strings are quoted where they contain spaces.

* ``MATERIAL "name" rgb r g b amb r g b emis r g b spec r g b shi n trans t``
  -> one BSDF (:func:`material_to_bsdf`): a diffuse lobe of colour ``rgb``
  and, for ``trans`` > 0, straight-through transmission of weight ``trans``
  (Tachyon's opacity mapping with opacity ``1 - trans``; the diffuse lobe
  weighs ``1 - trans``). ``emis`` > 0 makes the meshes of the material
  ``area`` emitters of radiance ``emis``. ``spec`` and ``shi`` are an
  OpenGL highlight, which neither Mitsuba's standard plugins nor the NFF
  mapping can express (AC3D has no mirror reflection, so ``spec`` does not
  become a mirror lobe): ignored, with one warning per file when a
  material has ``spec`` > 0. ``amb`` (the ambient term) is ignored without
  a warning; a path tracer's indirect light takes its place.
* ``OBJECT world|poly|group|light`` with ``kids n`` and its n children:
  transforms nest, a vertex of a child is in its parent's frame, so
  ``world = parent(rot * v + loc)`` with ``rot`` the 9 numbers of a 3x3
  matrix read row by row. ``name``, ``url``, ``texrep``, ``texoff``,
  ``crease``, ``subdiv``, ``hidden``, ``locked``, ``folded`` are read;
  ``data n`` skips the n characters after its line. ``texture`` (and so
  the ``u v`` of the references) is ignored with a warning; ``subdiv`` too
  (the control mesh is used). Hidden objects are rendered.
* ``OBJECT light`` -> a ``point`` emitter at the object's origin in world
  space, white, with NFF's intensity for one light (:func:`nff.light_intensity`:
  a white diffuse surface facing it reads 0.5 at the centre of the model).
* ``SURF 0xNN``, ``mat i``, ``refs k``: only polygons (type 0) become
  triangles; lines and closed lines (types 1 and 2) are no surfaces, they
  are counted and skipped with one warning per file. All triangles of one
  material and sidedness go into ONE in-memory ``mi.Mesh`` (in most files
  all surfaces of a material share their flags, and that is one mesh per
  material). A two-sided surface (bit 0x20) gets Mitsuba's ``twosided``
  BSDF; a one-sided surface is black from behind (Mitsuba cannot make it
  vanish from behind, as AC3D's back-face culling does). A polygon with
  fewer than 3 references or no area is dropped and counted (one warning
  per file).
* Shading: flat surfaces get their face's normal. Smooth surfaces (bit
  0x10) get vertex normals: at each vertex of a smooth polygon, the
  area-weighted mean of the normals of the object's smooth polygons that
  share the vertex (by index) and whose normals lie within the object's
  ``crease`` angle of this polygon's (61 degrees without a ``crease`` line).
* No camera in the format: a ``perspective`` sensor looks along -z from
  the front (+z) at the centre of the bounding box, 45 degrees wide on the
  shorter side, far enough for the box's bounding sphere to fill the view,
  with +y up, at 512x512 unless ``resolution=(w, h)`` is given.
* If the file has neither a light object nor an emissive material in use,
  the scene gets a ``constant`` environment emitter of radiance
  :data:`ENVIRONMENT` (it is also what camera rays that miss see) plus a
  ``point`` light at the camera (intensity as for light objects).
  :attr:`Ac3dInfo.default_lights` says so.

The dict holds live Mitsuba objects (the meshes and the BSDFs they share),
made for the variant that is active when the file is read.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import dataclass, field

import mitsuba as mi
import numpy as np

from . import nff, tachyon
from .errors import SceneFormatError

#: Samples per pixel of the sensor's sampler.
SAMPLE_COUNT = nff.SAMPLE_COUNT
#: The made-up camera: film size and field of view (degrees, shorter side).
DEFAULT_RESOLUTION = (512, 512)
FOV = 45.0
#: Crease angle (degrees) of objects without a ``crease`` line.
DEFAULT_CREASE = 61.0
#: Radiance of the constant environment of files without lights.
ENVIRONMENT = 0.25
#: The material of surfaces in a file without any MATERIAL (AC3D's default
#: white): rgb, amb, emis, spec, shi, trans.
DEFAULT_MATERIAL = ((1.0, 1.0, 1.0), (0.2, 0.2, 0.2), (0.0, 0.0, 0.0), (0.5, 0.5, 0.5), 10.0, 0.0)

OBJECT_KINDS = ("world", "poly", "group", "light")
_OBJECT_WORDS = ("name", "data", "texture", "texrep", "texoff", "rot", "loc", "url", "crease",
                 "subdiv", "hidden", "locked", "folded", "numvert", "numsurf", "kids")
_MATERIAL_FIELDS = (("rgb", 3, "r g b"), ("amb", 3, "r g b"), ("emis", 3, "r g b"),
                    ("spec", 3, "r g b"), ("shi", 1, "shininess"), ("trans", 1, "transparency"))
_SURFACE_TYPES = {0: "polygon", 1: "closed line", 2: "line"}
SMOOTH, TWO_SIDED = 0x10, 0x20

#: Largest world coordinate: float32 (the meshes' buffers, the camera's
#: transform) must hold it and the camera placed beyond it.
_LARGEST = 1e30

_WORD = re.compile(r'"((?:[^"\\]|\\.)*)"|(\S+)')
_INTEGER = re.compile(r"\+?[0-9]+")
_HEADER = re.compile(r"AC3D([0-9A-Fa-f]*)")


@dataclass(frozen=True)
class Ac3dInfo:
    """What the reader did, and what it made up (camera, lights)."""

    path: str
    #: The format version of the header (``AC3Db`` is 11).
    version: int
    #: OBJECT records, in all and per kind (world, poly, group, light).
    objects: int
    counts: dict[str, int]
    #: MATERIAL lines.
    materials: int
    #: SURF records of every type; polygons among them; lines and closed
    #: lines (skipped: they are no surfaces).
    surfaces: int
    polygons: int
    lines: int
    #: Polygons dropped for fewer than 3 references or no area.
    dropped: int
    #: Polygons flagged smooth (0x10) and two-sided (0x20).
    smooth: int = 0
    two_sided: int = 0
    triangles: int = 0
    meshes: int = 0
    #: Point lights from light objects; meshes that are area emitters.
    lights: int = 0
    emitters: int = 0
    #: The made-up lights of a file that has none: () or ('constant',
    #: 'point'); the constant environment's radiance (0 without it).
    default_lights: tuple[str, ...] = ()
    environment: float = 0.0
    #: The made-up camera: film size, field of view (degrees, shorter
    #: side), eye and target.
    resolution: tuple[int, int] = DEFAULT_RESOLUTION
    fov: float = FOV
    eye: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: What could not be expressed (texture, spec, subdiv), and every
    #: warning the reader gave, in order.
    ignored: tuple[str, ...] = ()
    warnings: tuple[str, ...] = field(default_factory=tuple)


# --------------------------------------------------------------------------
# Lines
# --------------------------------------------------------------------------

class _Lines:
    """The file as lines of words, each with its (1-based) line number.
    Blank lines are skipped. Quoted strings are one word (without the
    quotes); AC3D has no comments."""

    def __init__(self, path: str, text: str):
        self.path = path
        self.text = text.replace("\r\n", "\n").replace("\r", "\n")
        self.lines = self.text.split("\n")
        self.starts = np.cumsum([0] + [len(line) + 1 for line in self.lines]).tolist()
        self.index = 0                 # next line to read (0-based)
        last = [i for i, line in enumerate(self.lines) if line.strip()]
        #: Where "the end of the file" is reported: its last line with text.
        self.final = last[-1] + 1 if last else 1

    def error(self, line: int, reason: str) -> SceneFormatError:
        return SceneFormatError(self.path, line, reason)

    def next(self) -> tuple[list[str], int] | None:
        """Words and number of the next non-blank line; None at the end."""
        while self.index < len(self.lines):
            raw = self.lines[self.index]
            self.index += 1
            if raw.strip():
                return [m.group(1) if m.group(1) is not None else m.group(2)
                        for m in _WORD.finditer(raw)], self.index
        return None

    def expect(self, expected: str) -> tuple[list[str], int]:
        """The next line, which must exist (``expected`` names it)."""
        got = self.next()
        if got is None:
            raise self.error(self.final, f"expected {expected}, got the end of the file")
        return got

    def skip_characters(self, count: int, line: int) -> None:
        """Skip the ``count`` characters of a ``data`` string that start on
        the line after ``line``, and the end of the line they end on."""
        start = self.starts[self.index] if self.index < len(self.lines) else len(self.text)
        end = start + count
        if end > len(self.text):
            raise self.error(self.final, f"expected {count} characters of data after 'data "
                                         f"{count}' (line {line}), got the end of the file")
        at = max(np.searchsorted(self.starts, end, side="right") - 1, 0)
        rest = self.lines[at][end - self.starts[at]:] if at < len(self.lines) else ""
        if not rest.strip():
            self.index = at + 1
        elif end == self.starts[at]:
            self.index = at
        else:
            raise self.error(at + 1, f"expected the end of the line after the {count} characters "
                                     f"of 'data {count}' (line {line}), got {rest.strip()!r}")


def _number(token: str) -> float | None:
    """A finite float, or None (Python's float() also takes '1_0', 'nan')."""
    try:
        value = float(token)
    except ValueError:
        return None
    return value if math.isfinite(value) and "_" not in token else None


def _numbers(lines: _Lines, words: list[str], start: int, count: int, line: int,
             expected: str) -> list[float]:
    """``words[start:start + count]`` as finite floats, and nothing after."""
    values = []
    for token in words[start:start + count]:
        value = _number(token)
        if value is None:
            note = ""
            try:
                if not math.isfinite(float(token)):
                    note = " (numbers must be finite)"
            except ValueError:
                pass
            raise lines.error(line, f"expected {expected}, got {token!r}{note}")
        values.append(value)
    if len(values) < count:
        raise lines.error(line, f"expected {expected}, got {len(values)} before the end of the "
                                "line")
    if len(words) > start + count:
        raise lines.error(line, f"expected {expected}, got {words[start + count]!r} after them")
    return values


def _count(token: str) -> int | None:
    """A non-negative decimal integer, or None."""
    if not _INTEGER.fullmatch(token):
        return None
    try:
        return int(token)
    except ValueError:          # more digits than Python converts
        return None


def _integer(lines: _Lines, words: list[str], line: int, expected: str) -> int:
    """The one value of a ``keyword n`` line, a non-negative integer."""
    value = _count(words[1]) if len(words) == 2 else None
    if value is None:
        got = "nothing" if len(words) == 1 else repr(" ".join(words[1:]))
        raise lines.error(line, f"expected {expected}, got {got}")
    return value


def _string(lines: _Lines, words: list[str], line: int, expected: str) -> str:
    if len(words) != 2:
        got = "nothing" if len(words) < 2 else f"{len(words) - 1} words"
        raise lines.error(line, f"expected {expected} (quoted if it has spaces), got {got}")
    return words[1]


# --------------------------------------------------------------------------
# Parsed state
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class _Material:
    name: str
    rgb: tuple
    amb: tuple
    emis: tuple
    spec: tuple
    shi: float
    trans: float
    line: int = 0


@dataclass
class _Surface:
    flags: int
    material: int
    refs: list[int]
    line: int

    @property
    def kind(self) -> int:
        return self.flags & 0xF


@dataclass
class _Object:
    kind: str
    line: int
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    loc: np.ndarray = field(default_factory=lambda: np.zeros(3))
    crease: float = DEFAULT_CREASE
    vertices: list = field(default_factory=list)
    numvert_line: int = 0
    surfaces: list = field(default_factory=list)
    kids: int = 0


class _Bucket:
    """The polygons of one (material, two-sided) pair: (n, smooth) -> arrays
    of shape (k, n, 3) (flat) or (k, n, 6) (positions and normals)."""

    def __init__(self):
        self.polygons: dict[tuple[int, bool], list[np.ndarray]] = {}


# --------------------------------------------------------------------------
# Parser
# --------------------------------------------------------------------------

class _Parser:
    def __init__(self, path: str, text: str):
        self.path = path
        self.lines = _Lines(path, text)
        self.version = 0
        self.materials: list[_Material] = []
        self.counts = {k: 0 for k in OBJECT_KINDS}
        self.buckets: dict[tuple[int, bool], _Bucket] = {}
        self.light_positions: list[np.ndarray] = []
        self.surfaces = self.polygons = self.line_surfaces = self.dropped = 0
        self.smooth = self.two_sided = 0
        self.first_line_surface = 0
        #: what is warned about: key -> (message, lines)
        self.notes: dict[str, tuple[str, list[int]]] = {}

    def _note(self, key: str, message: str, line: int) -> None:
        self.notes.setdefault(key, (message, []))[1].append(line)

    # -- the file -----------------------------------------------------------
    def parse(self) -> "_Parser":
        lines = self.lines
        first = lines.next()
        if first is None:
            raise lines.error(1, "expected the header 'AC3Db', got an empty file")
        words, line = first
        match = _HEADER.fullmatch(words[0]) if len(words) == 1 else None
        if match is None:
            raise lines.error(line, "expected the header 'AC3Db' (AC3D and a hex version), got "
                                    f"{' '.join(words)!r}")
        self.version = int(match.group(1), 16) if match.group(1) else 0
        # Open parents: [world rotation, world translation, kids left, line].
        pending: list[list] = []
        while True:
            got = lines.next()
            if got is None:
                if pending:
                    _, _, left, parent = pending[-1]
                    raise lines.error(lines.final, f"expected {left} more child OBJECT"
                                                   f"{'s' if left > 1 else ''} of the OBJECT on "
                                                   f"line {parent}, got the end of the file")
                break
            words, line = got
            keyword = words[0]
            if keyword == "MATERIAL" and not pending:
                self._material(words, line)
                continue
            if keyword != "OBJECT":
                wanted = ("'OBJECT' (a child of the OBJECT on line "
                          f"{pending[-1][3]})" if pending else "'MATERIAL' or 'OBJECT'")
                raise lines.error(line, f"expected {wanted}, got {keyword!r}")
            rot, loc = (pending[-1][0], pending[-1][1]) if pending else (np.eye(3), np.zeros(3))
            obj = self._object(words, line)
            with np.errstate(all="ignore"):     # overflow: caught with the vertices
                world_rot = rot @ obj.rot
                world_loc = rot @ obj.loc + loc
            self._geometry(obj, world_rot, world_loc)
            if pending:
                pending[-1][2] -= 1
            if obj.kids:
                pending.append([world_rot, world_loc, obj.kids, line])
            while pending and pending[-1][2] == 0:
                pending.pop()
        return self

    def _material(self, words: list[str], line: int) -> None:
        lines = self.lines
        if len(words) < 2:
            raise lines.error(line, "expected a name after 'MATERIAL', got the end of the line")
        values = {}
        at = 2
        for key, count, what in _MATERIAL_FIELDS:
            expected = f"{key!r} and {count} number{'s' if count > 1 else ''} ({what})"
            if at >= len(words) or words[at] != key:
                got = repr(words[at]) if at < len(words) else "the end of the line"
                raise lines.error(line, f"expected {expected} in the MATERIAL, got {got}")
            values[key] = _numbers(lines, words[:at + 1 + count], at + 1, count, line,
                                   f"{count} number{'s' if count > 1 else ''} after {key!r} "
                                   f"({what})")
            at += 1 + count
        if at < len(words):
            raise lines.error(line, f"expected the end of the MATERIAL line after 'trans', got "
                                    f"{words[at]!r}")
        self.materials.append(_Material(
            name=words[1], rgb=tuple(values["rgb"]), amb=tuple(values["amb"]),
            emis=tuple(values["emis"]), spec=tuple(values["spec"]), shi=values["shi"][0],
            trans=values["trans"][0], line=line))
        if any(c > 0 for c in values["spec"]):
            self._note("spec", "'spec'/'shi' (the specular highlight of OpenGL shading)", line)

    def _object(self, words: list[str], line: int) -> _Object:
        """An OBJECT record up to and including its ``kids`` line."""
        lines = self.lines
        if len(words) != 2 or words[1] not in OBJECT_KINDS:
            got = repr(" ".join(words[1:])) if len(words) > 1 else "nothing"
            raise lines.error(line, f"expected an object kind after 'OBJECT' (one of "
                                    f"{', '.join(OBJECT_KINDS)}), got {got}")
        obj = _Object(words[1], line)
        self.counts[obj.kind] += 1
        seen: dict[str, int] = {}
        while True:
            words, at = lines.expect(f"'kids' to end the OBJECT on line {line}")
            keyword = words[0]
            if keyword not in _OBJECT_WORDS:
                raise lines.error(at, f"expected an OBJECT keyword ({', '.join(_OBJECT_WORDS)}) "
                                      f"in the OBJECT on line {line}, got {keyword!r}")
            if keyword in ("numvert", "numsurf", "rot", "loc") and keyword in seen:
                raise lines.error(at, f"expected one {keyword!r} in the OBJECT on line {line}, "
                                      f"got a second one (the first is on line {seen[keyword]})")
            seen[keyword] = at
            if keyword == "kids":
                obj.kids = _integer(lines, words, at, "the number of child objects after 'kids'")
                return obj
            if keyword in ("name", "url"):
                _string(lines, words, at, f"a string after {keyword!r}")
            elif keyword == "texture":
                _string(lines, words, at, "a file name after 'texture'")
                self._note("texture", "'texture' (image textures are not applied)", at)
            elif keyword in ("texrep", "texoff"):
                _numbers(lines, words, 1, 2, at, f"2 numbers after {keyword!r} (u v)")
            elif keyword == "rot":
                obj.rot = np.asarray(_numbers(lines, words, 1, 9, at, "9 numbers after 'rot' "
                                              "(a 3x3 matrix, row by row)")).reshape(3, 3)
            elif keyword == "loc":
                obj.loc = np.asarray(_numbers(lines, words, 1, 3, at,
                                              "3 numbers after 'loc' (x y z)"))
            elif keyword == "crease":
                (obj.crease,) = _numbers(lines, words, 1, 1, at,
                                         "1 number after 'crease' (an angle in degrees)")
            elif keyword == "subdiv":
                _integer(lines, words, at, "a subdivision level after 'subdiv'")
                self._note("subdiv", "'subdiv' (subdivision surfaces are not built; the "
                                     "control mesh is used)", at)
            elif keyword in ("hidden", "locked", "folded"):
                if len(words) != 1:
                    raise lines.error(at, f"expected nothing after {keyword!r}, got "
                                          f"{words[1]!r}")
            elif keyword == "data":
                count = _integer(lines, words, at, "a number of characters after 'data'")
                lines.skip_characters(count, at)
            elif keyword == "numvert":
                self._vertices(obj, words, at)
            elif keyword == "numsurf":
                self._surfaces(obj, words, at)

    def _vertices(self, obj: _Object, words: list[str], line: int) -> None:
        lines = self.lines
        count = _integer(lines, words, line, "the number of vertices after 'numvert'")
        obj.numvert_line = line
        vertices = obj.vertices
        for i in range(count):
            expected = f"3 numbers (x y z) for vertex {i} of 'numvert {count}' (line {line})"
            row, at = lines.expect(expected)
            vertices.append(_numbers(lines, row, 0, 3, at, expected))

    def _surfaces(self, obj: _Object, words: list[str], line: int) -> None:
        lines = self.lines
        count = _integer(lines, words, line, "the number of surfaces after 'numsurf'")
        numvert = len(obj.vertices)
        for i in range(count):
            where = f"surface {i} of 'numsurf {count}' (line {line})"
            row, at = lines.expect(f"'SURF' ({where})")
            if row[0] != "SURF":
                raise lines.error(at, f"expected 'SURF' ({where}), got {row[0]!r}")
            flags = _flags(lines, row, at)
            surf_line = at
            row, at = lines.expect(f"'mat' or 'refs' for the SURF on line {surf_line}")
            material = 0
            if row[0] == "mat":
                material = _integer(lines, row, at, "a material index after 'mat'")
                if material >= len(self.materials) and (self.materials or material > 0):
                    raise lines.error(at, f"expected a material index below "
                                          f"{len(self.materials)} (the MATERIALs before the "
                                          f"objects), got {material}")
                row, at = lines.expect(f"'refs' for the SURF on line {surf_line}")
            if row[0] != "refs":
                raise lines.error(at, f"expected 'refs' for the SURF on line {surf_line}, got "
                                      f"{row[0]!r}")
            k = _integer(lines, row, at, "the number of vertex references after 'refs'")
            refs_line = at
            refs = []
            for j in range(k):
                expected = (f"a vertex index and 2 numbers (index u v) for reference {j} of "
                            f"'refs {k}' (line {refs_line})")
                row, at = lines.expect(expected)
                index = _count(row[0])
                if len(row) != 3 or index is None:
                    got = repr(row[0]) if index is None else f"{len(row)} values"
                    raise lines.error(at, f"expected {expected}, got {got}")
                if index >= numvert:
                    where_v = (f"'numvert {numvert}' on line {obj.numvert_line}"
                               if obj.numvert_line else "no 'numvert' before this surface")
                    raise lines.error(at, f"expected a vertex index below {numvert} ({where_v}), "
                                          f"got {index}")
                _numbers(lines, row, 1, 2, at, f"2 texture coordinates (u v) after the vertex "
                                               f"index of reference {j}")
                refs.append(index)
            obj.surfaces.append(_Surface(flags, material, refs, surf_line))

    # -- geometry -----------------------------------------------------------
    def _geometry(self, obj: _Object, rot: np.ndarray, loc: np.ndarray) -> None:
        """World positions of the object's vertices; its polygons into the
        buckets; its light."""
        if obj.kind == "light":
            if not np.all(np.abs(loc) <= _LARGEST):
                raise self.lines.error(obj.line, f"expected a light position within "
                                                 f"+-{_LARGEST:g} in world space, got "
                                                 f"{np.abs(loc).max():.3g}")
            self.light_positions.append(loc)
        self.surfaces += len(obj.surfaces)
        polygons = []
        for surface in obj.surfaces:
            if surface.kind != 0:
                self.line_surfaces += 1
                if not self.first_line_surface:
                    self.first_line_surface = surface.line
                continue
            self.polygons += 1
            self.smooth += bool(surface.flags & SMOOTH)
            self.two_sided += bool(surface.flags & TWO_SIDED)
            if len(surface.refs) < 3:
                self.dropped += 1
                continue
            polygons.append(surface)
        if not polygons:
            return
        with np.errstate(all="ignore"):
            world = np.asarray(obj.vertices, dtype=np.float64) @ rot.T + loc
        if not np.all(np.abs(world) <= _LARGEST):
            raise self.lines.error(obj.numvert_line, f"expected vertex coordinates within "
                                   f"+-{_LARGEST:g} in world space (after the 'rot' and 'loc' "
                                   f"of the OBJECT on line {obj.line} and its parents), got "
                                   f"{np.abs(world).max():.3g}")
        normals = _smooth_normals(world, [s for s in polygons if s.flags & SMOOTH], obj.crease)
        for surface in polygons:
            smooth = bool(surface.flags & SMOOTH)
            key = (surface.material, bool(surface.flags & TWO_SIDED))
            bucket = self.buckets.setdefault(key, _Bucket())
            data = world[surface.refs]
            if smooth:
                data = np.concatenate([data, normals[id(surface)]], axis=1)
            bucket.polygons.setdefault((len(surface.refs), smooth), []).append(data)


def _flags(lines: _Lines, words: list[str], line: int) -> int:
    expected = "a flag number after 'SURF' (0xNN: the type in the low 4 bits)"
    token = words[1] if len(words) == 2 else None
    value = None
    if token is not None:
        try:
            value = int(token[2:], 16) if token[:2].lower() == "0x" else int(token, 10)
        except ValueError:
            value = None
        if value is not None and (value < 0 or "_" in token or not token.isascii()):
            value = None
    if value is None:
        got = repr(token) if token is not None else (
            "nothing" if len(words) < 2 else repr(" ".join(words[1:])))
        raise lines.error(line, f"expected {expected}, got {got}")
    if value & 0xF not in _SURFACE_TYPES:
        raise lines.error(line, f"expected a surface type 0 (polygon), 1 (closed line) or 2 "
                                f"(line) in the low 4 bits of 'SURF {token}', got type "
                                f"{value & 0xF}")
    return value


def _smooth_normals(world: np.ndarray, surfaces: list[_Surface], crease: float) -> dict:
    """Per smooth surface (by id), its vertex normals (n, 3): at each corner
    the area-weighted sum of the normals of the smooth surfaces that share
    the vertex index and lie within ``crease`` degrees, normalised (zero
    where there is none: ``nff.polygon_pieces`` then uses the plane's)."""
    if not surfaces:
        return {}
    sizes = np.array([len(s.refs) for s in surfaces])
    vertex = np.concatenate([np.asarray(s.refs, dtype=np.int64) for s in surfaces])
    face = np.repeat(np.arange(len(surfaces)), sizes)
    # Newell's normal of each polygon (2 * area * unit normal).
    newell = np.zeros((len(surfaces), 3))
    for n in np.unique(sizes):
        rows = np.flatnonzero(sizes == n)
        verts = world[np.asarray([surfaces[r].refs for r in rows])]
        centred = verts - verts.mean(axis=1, keepdims=True)
        newell[rows] = np.cross(centred, np.roll(centred, -1, axis=1)).sum(axis=1)
    unit, _ = nff._unit(newell)
    # Every pair of corners on the same vertex.
    order = np.argsort(vertex, kind="stable")
    sorted_vertex = vertex[order]
    starts = np.flatnonzero(np.r_[True, sorted_vertex[1:] != sorted_vertex[:-1]])
    counts = np.diff(np.r_[starts, len(vertex)])
    group = np.repeat(np.arange(len(starts)), counts)
    reps = counts[group]
    first = np.repeat(np.arange(len(vertex)), reps)
    offset = np.arange(len(first)) - np.repeat(np.cumsum(reps) - reps, reps)
    second = starts[group[first]] + offset
    a, b = order[first], order[second]
    cos_crease = math.cos(math.radians(min(max(crease, 0.0), 180.0)))
    close = (unit[face[a]] * unit[face[b]]).sum(axis=1) >= cos_crease - 1e-9
    sums = np.zeros((len(vertex), 3))
    np.add.at(sums, a[close], newell[face[b[close]]])
    normals, _ = nff._unit(sums)
    ends = np.cumsum(sizes)
    return {id(s): normals[e - n:e] for s, n, e in zip(surfaces, sizes, ends)}


# --------------------------------------------------------------------------
# Mitsuba mapping
# --------------------------------------------------------------------------

def material_to_bsdf(rgb, trans: float = 0.0, two_sided: bool = True) -> dict:
    """A Mitsuba BSDF dict for an AC3D material.

    Tachyon's mapping (:func:`tachyon.portable_bsdf`) with diffuse
    weight ``1 - trans``, no mirror and opacity ``1 - trans``: a diffuse
    lobe of colour ``rgb`` (clamped to 0..1) of weight ``1 - trans``,
    blended with the ``null`` BSDF (straight-through transmission, no
    refraction) of weight ``trans``, which is the alpha blending AC3D
    shows. ``spec``/``shi`` (an OpenGL highlight) have no counterpart.
    ``two_sided``: the reflective lobe wrapped in ``twosided``; without it
    the surface is black from behind.
    """
    t = min(max(float(trans), 0.0), 1.0)
    bsdf = tachyon.portable_bsdf(rgb, 1.0 - t, 0.0, 1.0 - t)
    return bsdf if two_sided else _one_sided(bsdf)


def _one_sided(bsdf: dict) -> dict:
    """``bsdf`` with every ``twosided`` wrapper replaced by what it wraps."""
    if bsdf.get("type") == "twosided":
        return _one_sided(bsdf["bsdf"])
    return {k: _one_sided(v) if isinstance(v, dict) else v for k, v in bsdf.items()}


def default_sensor(low, high, resolution=DEFAULT_RESOLUTION) -> tuple[dict, np.ndarray,
                                                                       np.ndarray]:
    """A ``perspective`` sensor that frames the box ``low``..``high`` from
    the front: it looks along -z at the box's centre, +y up, ``FOV``
    degrees on the shorter side, at the distance where the box's bounding
    sphere just fills that angle. Also returns the eye and the target."""
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    centre = (low + high) / 2
    radius = float(np.linalg.norm(high - low)) / 2 or 1.0
    # Tiny models far from the origin: keep the camera a float32 step away.
    radius = max(radius, 1e-6 * float(np.abs(centre).max()), 1e-30)
    distance = radius / math.sin(math.radians(FOV / 2))
    eye = centre + np.array([0.0, 0.0, distance])
    width, height = resolution
    sensor = {
        "type": "perspective", "fov": FOV, "fov_axis": "smaller",
        "near_clip": 1e-3 * distance, "far_clip": 2.0 * (distance + radius),
        "to_world": mi.ScalarTransform4f().look_at(origin=eye.tolist(), target=centre.tolist(),
                                                    up=[0.0, 1.0, 0.0]),
        "film": {"type": "hdrfilm", "width": int(width), "height": int(height),
                 "pixel_format": "rgb", "rfilter": {"type": "box"}},
        "sampler": {"type": "independent", "sample_count": SAMPLE_COUNT},
    }
    return sensor, eye, centre


def _build(parser: _Parser) -> list:
    """Per (material, two-sided): ``(key, (positions, faces, normals) or
    None)``; counts the polygons dropped for no area into the parser."""
    built = []
    for key, bucket in parser.buckets.items():
        pieces = []
        for (n, smooth), arrays in bucket.polygons.items():
            piece, lost = nff.polygon_pieces(np.stack(arrays), n, smooth)
            parser.dropped += lost
            pieces.append(piece)
        pieces = [p for p in pieces if p is not None and len(p.faces)]
        built.append((key, nff._merge(pieces) if pieces else None))
    return built


# --------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------

def read_ac3d(path: str | os.PathLike, **options) -> dict:
    """The Mitsuba scene dict of an AC3D file (see :func:`read_ac3d_with_info`)."""
    return read_ac3d_with_info(path, **options)[0]


def read_ac3d_with_info(path: str | os.PathLike, *,
                        resolution: tuple[int, int] = DEFAULT_RESOLUTION,
                        load=mi.load_dict) -> tuple[dict, Ac3dInfo]:
    """``(scene_dict, info)`` for an AC3D ``.ac`` file.

    ``resolution``: (width, height) of the made-up camera's film.
    ``load`` makes each BSDF and emitter from its dict (``mi.load_dict``;
    ``timebound convert`` passes one that remembers the dicts).

    Raises :class:`SceneFormatError` (file:line: what was expected) for a
    file that is not valid AC3D, and ``OSError`` if it cannot be read.
    Warns (``UserWarning``) once per file for: line surfaces skipped,
    degenerate polygons dropped, and the things that cannot be expressed
    (texture, spec, subdiv).
    """
    path = os.fspath(path)
    width, height = resolution
    if not all(isinstance(v, (int, np.integer)) and 1 <= v <= nff.MAX_RESOLUTION
               for v in (width, height)):
        raise ValueError(f"resolution must be two integers from 1 to {nff.MAX_RESOLUTION} "
                         f"(width, height), got {resolution!r}")
    with open(path, "rb") as f:
        text = f.read().decode("latin-1")
    parser = _Parser(path, text).parse()
    # All geometry first, in numpy: nothing Mitsuba is made for a bad file.
    built = _build(parser)
    points = [mesh[0] for _, mesh in built if mesh is not None]
    if points:
        low = np.min([p.min(axis=0) for p in points], axis=0)
        high = np.max([p.max(axis=0) for p in points], axis=0)
    elif parser.light_positions:
        low, high = np.min(parser.light_positions, axis=0), np.max(parser.light_positions, axis=0)
    else:
        low = high = np.zeros(3)
    sensor, eye, target = default_sensor(low, high, (width, height))
    scene = {"type": "scene", "sensor": sensor}

    triangles = meshes = emitters = 0
    bsdfs: dict[tuple[int, bool], object] = {}
    for (m, two_sided), mesh in built:
        if mesh is None:
            continue
        material = parser.materials[m] if parser.materials else _Material("", *DEFAULT_MATERIAL)
        if (m, two_sided) not in bsdfs:
            bsdfs[m, two_sided] = load(material_to_bsdf(material.rgb, material.trans, two_sided))
        emitter = None
        if any(c > 0 for c in material.emis):
            emitter = load({"type": "area", "radiance": {
                "type": "rgb", "value": [max(float(c), 0.0) for c in material.emis]}})
            emitters += 1
        name = f"mesh_{m}" + ("" if two_sided else "_onesided")
        scene[name] = nff._make_mesh(name, *mesh, bsdfs[m, two_sided], emitter=emitter)
        triangles += len(mesh[1])
        meshes += 1

    count = len(parser.light_positions)
    for i, position in enumerate(parser.light_positions):
        power = nff.light_intensity(position, target, count) or \
            nff.light_intensity(eye, target, count)
        scene[f"light_{i}"] = {"type": "point", "position": position.tolist(),
                               "intensity": {"type": "rgb", "value": [power] * 3}}
    default_lights: tuple[str, ...] = ()
    environment = 0.0
    if not count and not emitters:
        default_lights, environment = ("constant", "point"), ENVIRONMENT
        scene["environment"] = {"type": "constant",
                                "radiance": {"type": "rgb", "value": [ENVIRONMENT] * 3}}
        scene["camera_light"] = {"type": "point", "position": eye.tolist(), "intensity": {
            "type": "rgb", "value": [nff.light_intensity(eye, target, 1)] * 3}}

    messages = []
    if parser.line_surfaces:
        messages.append(f"{path}:{parser.first_line_surface}: skipped {parser.line_surfaces} "
                        "line surface(s) (SURF types 1 and 2, lines and closed lines, are no "
                        "surfaces)")
    if parser.dropped:
        messages.append(f"{path}: dropped {parser.dropped} degenerate polygon(s) (fewer than 3 "
                        "vertices or no area)")
    for message, lines in parser.notes.values():
        messages.append(tachyon.unsupported_note(path, message, lines))
    for message in messages:
        warnings.warn(message, stacklevel=2)

    info = Ac3dInfo(
        path=path, version=parser.version, objects=sum(parser.counts.values()),
        counts=dict(parser.counts), materials=len(parser.materials), surfaces=parser.surfaces,
        polygons=parser.polygons, lines=parser.line_surfaces, dropped=parser.dropped,
        smooth=parser.smooth, two_sided=parser.two_sided, triangles=triangles, meshes=meshes,
        lights=count, emitters=emitters, default_lights=default_lights, environment=environment,
        resolution=(int(width), int(height)), fov=FOV, eye=tuple(eye.tolist()),
        target=tuple(target.tolist()), ignored=tuple(parser.notes), warnings=tuple(messages))
    return scene, info
