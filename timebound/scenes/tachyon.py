"""Reader for the scene language of John E. Stone's Tachyon ray tracer
(``.dat`` files), producing a Mitsuba 3 scene dict.

``read_tachyon(path)`` returns a dict that ``mi.load_dict`` accepts;
``read_tachyon_with_info(path)`` also returns a :class:`TachyonInfo` with what
the dict cannot carry (background colour, ray depth, antialiasing) and what the
reader did (counts, degenerate primitives dropped, what was ignored).

Conventions are those of the NFF reader (:mod:`timebound.scenes.nff`), whose
helpers this module imports: the token stream (``nff._Tokens``, with ``#``
comments and a line per token), polygon/cone tessellation
(``nff.polygon_pieces``, ``nff.cone_piece``, ``nff.sphere_rows``,
``nff._merge``), in-memory meshes (``nff._make_mesh``), the BSDF lobes
(``nff.portable_bsdf``, ``nff._blend``). Everything is parsed and built in
numpy before any Mitsuba object is made, so a bad file returns nothing;
errors are :class:`SceneFormatError` (``file:line: expected ..., got ...``).

How the language maps
---------------------

* Keywords are case-insensitive (texture *names* are case-sensitive, as in
  Tachyon). ``BEGIN_SCENE`` ... ``END_SCENE`` frame the file; a file that ends
  before ``END_SCENE`` is truncated and raises.
* ``RESOLUTION w h`` -> the film. ``CAMERA ... END_CAMERA`` -> the sensor
  (:func:`camera_to_sensor`): ``ZOOM``, ``ASPECTRATIO``, ``CENTER``,
  ``VIEWDIR``, ``UPDIR``, ``PROJECTION PERSPECTIVE | ORTHOGRAPHIC |
  PERSPECTIVE_DOF`` (``perspective`` / ``orthographic`` / ``thinlens`` with
  ``FOCALLENGTH`` and ``APERTURE``). ``RAYDEPTH n`` -> ``info.max_depth =
  n + 1`` (see :class:`TachyonInfo`), ``ANTIALIASING`` -> ``info.antialiasing``.
* ``BACKGROUND`` -> ``info.background`` only (what missing rays return in
  Tachyon; an emitter would also light the scene).
* ``LIGHT`` -> a point light; ``SPOTLIGHT`` -> a spot (``FALLOFF_START`` /
  ``FALLOFF_END`` in degrees from the axis -> ``beam_width`` /
  ``cutoff_angle``: full intensity inside, a linear fall to zero between, in
  both renderers); ``DIRECTIONAL_LIGHT`` -> ``directional`` (``DIRECTION`` is
  taken as the direction the light travels, Mitsuba's convention, and the
  irradiance is ``pi * colour``: exact). ``RAD`` is ignored: Tachyon shades
  with a point light (shadow rays to the centre, hard shadows, see the
  reference renders) and only *draws* the light as a small sphere of its
  colour; a point light gives exactly that lighting, while a sphere area
  light would add penumbrae and noise that Tachyon does not have. The drawn
  dot is lost (2balls shows one). By default the light is a
  ``classic_light`` (:func:`classic_light`): Tachyon's falloff exactly,
  ``ATTENUATION`` included (none without it). With ``portable=True`` it is
  Mitsuba's ``point`` or ``spot`` (:func:`light_intensity`): ``ATTENUATION``
  is exact when purely quadratic, otherwise matched at the reference distance
  with a warning (a constant term alone only scales the light and is not
  warned about).
* ``TEXDEF`` / ``TEXALIAS`` / inline ``TEXTURE`` -> one material each (equal
  texture bodies are one material); :func:`material_to_bsdf`.
* ``SPHERE`` -> ``sphere`` shapes; everything else is triangles, and all
  triangles of one material go into ONE in-memory ``mi.Mesh``: ``TRI``,
  ``STRI`` (its normals kept), ``VCSTRI`` (vertex colours ignored),
  ``VERTEXARRAY`` (``TRIMESH`` / ``TRISTRIP``), ``PLANE`` (a square of half
  side ``PLANE_SCALE`` times the scene's size), ``RING`` (a flat annulus),
  ``FCYLINDER`` (an open tube, smooth normals, as Tachyon's has no caps),
  ``CYLINDER`` (Tachyon's is INFINITE: a tube as long as the planes are
  wide), ``POLYCYLINDER`` (tubes between the points and a sphere at each
  point, as Tachyon builds it), ``BOX`` (12 triangles).
* Not expressible, parsed and reported by a warning naming keyword and line:
  ``FOG``, ``BACKGROUND_GRADIENT``, ``SHADER_MODE``, ``OUTFILE``, ``VERBOSE``,
  ``FRUSTUM``, ``PROJECTION FISHEYE``, ``SCAPE``, ``TPOLYFILE``, ``MGFFILE``,
  ``SCALARVOL``. ``TRANSMODE`` and ``OUTLINE`` (and, with ``portable=True``,
  ``AMBIENT`` and ``PHONG``) are collected into one warning per file.
* Degenerate primitives (no area, no radius, no length) are dropped, counted
  per keyword and reported by one warning per file.

The dict holds live Mitsuba objects (meshes and their shared BSDFs), made for
the variant that is active when the file is read.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from typing import Callable

import mitsuba as mi
import numpy as np

from .. import classic
from . import nff
from .errors import SceneFormatError

#: Samples per pixel of the sensor's sampler (Tachyon's ANTIALIASING is in
#: ``info.antialiasing``; a path tracer needs its own sample count).
SAMPLE_COUNT = nff.SAMPLE_COUNT
#: Facets around cylinders; rings get twice as many, spheres that must be
#: tessellated (see :func:`_sphere_piece`) this many stacks and twice as
#: many slices.
SEGMENTS = nff.CONE_SEGMENTS
#: Shading terms beyond diffuse, mirror and opacity that the classic BSDF
#: expresses (timebound.classic); the rest are warned about and ignored.
CLASSIC_TERMS = ("AMBIENT", "PHONG", "TEXFUNC 4 (wood)")
#: Half side of the square standing in for an infinite PLANE, and half
#: length of an infinite CYLINDER, in units of the scene's size (the diagonal
#: of the box around the finite geometry and the camera). At 200 the edge of
#: a floor lies within a pixel of the horizon in the example scenes.
PLANE_SCALE = 200.0
#: Tachyon's defaults (rt_newscene): resolution, ray depth.
DEFAULT_RESOLUTION = (512, 512)
DEFAULT_RAYDEPTH = 6
#: RAYDEPTH + 1 (``info.max_depth``) must be a 32-bit integer for Mitsuba.
MAX_RAYDEPTH = 2**31 - 2

#: Tachyon's 3D checker colours (texture.c, checker_texture).
CHECKER_ODD = (1.0, 0.2, 0.0)
CHECKER_EVEN = (0.0, 0.2, 1.0)

_TEXFUNC_NAMES = {0: "constant", 1: "3D checker", 2: "grit", 3: "marble", 4: "wood",
                  5: "gradient", 6: "cylindrical checker", 7: "spherical image map",
                  8: "cylindrical image map", 9: "planar image map", 10: "volume image map"}

_OBJECTS = ("SPHERE", "PLANE", "RING", "CYLINDER", "FCYLINDER", "POLYCYLINDER", "BOX",
            "TRI", "STRI", "VCSTRI", "VERTEXARRAY")
_LIGHTS = ("LIGHT", "SPOTLIGHT", "DIRECTIONAL_LIGHT")
_UNSUPPORTED_OBJECTS = ("SCAPE", "TPOLYFILE", "MGFFILE", "SCALARVOL")
_SCENE_WORDS = ("BEGIN_SCENE", "END_SCENE", "RESOLUTION", "CAMERA", "END_CAMERA", "BACKGROUND",
                "BACKGROUND_GRADIENT", "FOG", "TEXDEF", "TEXALIAS", "OUTFILE", "VERBOSE",
                "SHADER_MODE", "END_SHADER_MODE", "END_VERTEXARRAY")
_FIELD_WORDS = (
    "PROJECTION", "PERSPECTIVE", "ORTHOGRAPHIC", "PERSPECTIVE_DOF", "FISHEYE", "ZOOM",
    "ASPECTRATIO", "ANTIALIASING", "RAYDEPTH", "CENTER", "VIEWDIR", "UPDIR", "FOCALLENGTH",
    "APERTURE", "FRUSTUM", "RAD", "COLOR", "ATTENUATION", "CONSTANT", "LINEAR", "QUADRATIC",
    "DIRECTION", "FALLOFF_START", "FALLOFF_END", "NORMAL", "INNER", "OUTER", "AXIS", "BASE",
    "APEX", "POINTS", "MIN", "MAX", "V0", "V1", "V2", "N0", "N1", "N2", "C0", "C1", "C2",
    "NUMVERTS", "COORDS", "NORMALS", "COLORS", "TRISTRIP", "TRIMESH", "TEXTURE", "AMBIENT",
    "DIFFUSE", "SPECULAR", "OPACITY", "PHONG", "PLASTIC", "METAL", "PHONG_SIZE", "TRANSMODE",
    "OUTLINE", "OUTLINE_WIDTH", "TEXFUNC", "ROTATE", "SCALE", "UAXIS", "VAXIS", "WAXIS",
    "START", "END", "DENSITY", "EXP", "EXP2", "RES", "ROT", "FILE", "DIM", "TOPVAL",
    "BOTTOMVAL", "TOPCOLOR", "BOTTOMCOLOR", "SKY_SPHERE", "SKY_ORTHO_PLANE")
#: Every word of the language (upper case): a number that runs into one of
#: these simply stopped, and the error names the line where it stopped.
KEYWORDS = frozenset(_OBJECTS + _LIGHTS + _UNSUPPORTED_OBJECTS + _SCENE_WORDS + _FIELD_WORDS)


@dataclass(frozen=True)
class TachyonInfo:
    """What a scene dict cannot hold, and what the reader did."""

    path: str
    #: ``BACKGROUND`` colour (black without one): what camera rays that miss
    #: should see. Not an emitter; composite it yourself if you want it.
    background: tuple[float, float, float]
    #: The ``max_depth`` to give Mitsuba's ``path`` integrator: ``RAYDEPTH +
    #: 1``. Tachyon's RAYDEPTH counts traced rays (the camera ray is 1, and
    #: every traced ray gets direct light by shadow rays that are not
    #: counted); Mitsuba counts path segments and its next-event estimation
    #: at the n-th hit is segment n + 1.
    max_depth: int
    #: ``RAYDEPTH`` as written (Tachyon's default 6 without one).
    raydepth: int
    #: ``ANTIALIASING``: extra jittered rays per pixel in Tachyon.
    antialiasing: int
    resolution: tuple[int, int]
    #: 'perspective', 'orthographic' or 'thinlens'; the vertical field of
    #: view in degrees (None for orthographic).
    projection: str
    fov: float | None
    #: Statements read, by keyword (objects, lights, TEXDEF, TEXALIAS).
    counts: dict[str, int]
    #: Degenerate primitives dropped, in all and per keyword.
    dropped: int
    dropped_by_kind: dict[str, int] = field(default_factory=dict)
    triangles: int = 0
    meshes: int = 0
    #: Mitsuba ``sphere`` shapes (spheres whose texture needs a mesh are
    #: tessellated and counted in ``triangles`` instead).
    spheres: int = 0
    lights: int = 0
    #: Shading terms that cannot be expressed (AMBIENT, PHONG, ...).
    ignored: tuple[str, ...] = ()
    #: Unsupported keywords (and other things warned about) -> their lines.
    unsupported: dict[str, list[int]] = field(default_factory=dict)
    #: The point at which light intensities match Tachyon's
    #: (:func:`light_intensity`).
    reference_point: tuple[float, float, float] = (0.0, 0.0, 0.0)


# --------------------------------------------------------------------------
# Tokens
# --------------------------------------------------------------------------

class _Tokens(nff._Tokens):
    """NFF's token stream (``#`` comments, a line per token, finite
    numbers); a "directive" is any keyword of the Tachyon language, wherever
    it stands on its line (Tachyon writes several on one line)."""

    def starts_directive(self, index: int) -> bool:
        return self.tokens[index].upper() in KEYWORDS


# --------------------------------------------------------------------------
# Parsed state
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class _Texture:
    """One Tachyon texture body. Equal bodies are one material; ``line``
    (where it was defined) does not count for equality."""

    ambient: float = 0.1          # Tachyon's default texture (parse.c)
    diffuse: float = 0.9
    specular: float = 0.0
    opacity: float = 1.0
    phong: float = 0.0
    phong_size: float = 100.0
    phong_type: str = "PLASTIC"
    color: tuple = (1.0, 1.0, 1.0)
    func: int = 0
    image: str | None = None       # resolved path of an image map
    center: tuple = (0.0, 0.0, 0.0)
    rotate: tuple = (0.0, 0.0, 0.0)
    scale: tuple = (1.0, 1.0, 1.0)
    uaxis: tuple = (1.0, 0.0, 0.0)
    vaxis: tuple = (0.0, 1.0, 0.0)
    line: int = field(default=0, compare=False)

    @property
    def mapping(self) -> str:
        """'checker', 'wood', 'sphere', 'cylinder', 'plane' (image maps) or
        'constant' (TEXFUNC 0 and the procedural textures that fall back to
        the colour)."""
        return {1: "checker", 4: "wood", 7: "sphere", 8: "cylinder",
                9: "plane"}.get(self.func, "constant")


@dataclass
class _Camera:
    line: int
    projection: str = "PERSPECTIVE"
    zoom: float = 1.0
    aspect: float = 1.0
    antialiasing: int = 0
    raydepth: int = DEFAULT_RAYDEPTH
    center: tuple = ()
    view: tuple = ()
    up: tuple = ()
    focal_length: float = 1.0
    aperture: float = 0.0


@dataclass
class _Light:
    kind: str                      # LIGHT, SPOTLIGHT, DIRECTIONAL_LIGHT
    line: int
    color: tuple
    center: tuple = (0.0, 0.0, 0.0)
    direction: tuple = (0.0, 0.0, 1.0)
    attenuation: tuple = (1.0, 0.0, 0.0)
    attenuation_line: int = 0
    falloff: tuple = (0.0, 0.0)


class _Bucket:
    """Everything of one material, as flat float lists per source keyword."""

    def __init__(self, texture: _Texture):
        self.texture = texture
        self.polygons: dict[tuple[str, bool], list[float]] = {}   # (kind, normals) -> 9/18 each
        self.cones: dict[str, list[float]] = {}      # 8 each (base, r, apex, r)
        self.cylinders: list[float] = []             # 7 each (center, axis, r): infinite
        self.rings: list[float] = []                 # 8 each (center, normal, inner, outer)
        self.boxes: list[float] = []                 # 6 each (min, max)
        self.planes: list[float] = []                # 6 each (center, normal)
        self.spheres: dict[str, list[float]] = {}    # 4 each


# --------------------------------------------------------------------------
# Parser
# --------------------------------------------------------------------------

class _Parser:
    """Reads the statements of one file into plain Python state."""

    def __init__(self, path: str, text: str):
        self.path = path
        self.folder = os.path.dirname(os.path.abspath(path))
        self.tokens = _Tokens(path, text)
        self.resolution = DEFAULT_RESOLUTION
        self.camera: _Camera | None = None
        self.background = (0.0, 0.0, 0.0)
        self.lights: list[_Light] = []
        self.textures: dict[str, _Texture] = {}
        self.images: dict[str, np.ndarray] = {}
        self.buckets: dict[_Texture, _Bucket] = {}
        self.counts: dict[str, int] = {}
        #: what is warned about: key -> (message, lines)
        self.notes: dict[str, tuple[str, list[int]]] = {}
        #: shading terms beyond diffuse, mirror and opacity: name -> lines
        #: of the textures using them (which BSDF can express which is the
        #: mapping's business: CLASSIC_TERMS)
        self.terms: dict[str, list[int]] = {}

    # -- small readers ------------------------------------------------------
    def _error(self, index: int, reason: str) -> SceneFormatError:
        return self.tokens.error(index, reason)

    def _got(self, index: int) -> str:
        """'got ...' for the token at ``index`` (or the end of the file)."""
        tokens = self.tokens
        if index >= len(tokens.tokens):
            return "got the end of the file"
        return f"got {tokens.tokens[index]!r}"

    def _peek(self) -> str | None:
        token = self.tokens.peek()
        return None if token is None else token.upper()

    def _expect(self, keyword: str, context: str) -> int:
        """Take ``keyword`` (any case); its line."""
        tokens = self.tokens
        index = tokens.pos
        if index >= len(tokens.tokens) or tokens.tokens[index].upper() != keyword:
            raise self._error(index, f"expected {keyword!r} {context}, {self._got(index)}")
        tokens.pos += 1
        return tokens.lines[index]

    def _word(self, what: str) -> tuple[str, int]:
        tokens = self.tokens
        if tokens.at_end():
            raise self._error(tokens.pos, f"expected {what}, got the end of the file")
        return tokens.take()

    def _numbers(self, keyword: str, count: int, what: str) -> list[float]:
        noun = "number" if count == 1 else "numbers"
        return self.tokens.numbers(count, f"{count} {noun} after {keyword!r} ({what})")

    def _integer(self, keyword: str, what: str, minimum: int) -> int:
        return self.tokens.integer(f"an integer >= {minimum} after {keyword!r} ({what})", minimum)

    def _fields(self, kind: str, line: int, spec: dict[str, tuple[int, str, bool]]) -> dict:
        """Keyword-number fields of a statement, in any order, each at most
        once; stops at the first token that is not one of them. Missing
        required fields raise, naming the statement and its line."""
        tokens = self.tokens
        values: dict[str, list[float]] = {}
        while True:
            key = self._peek()
            if key not in spec or key in values:
                break
            tokens.pos += 1
            count, what, _ = spec[key]
            values[key] = self._numbers(key, count, what)
        for key, (count, what, required) in spec.items():
            if required and key not in values:
                raise self._error(tokens.pos, f"expected {key!r} ({what}) in the {kind} on line "
                                              f"{line}, {self._got(tokens.pos)}")
        return values

    def _note(self, key: str, message: str, line: int) -> None:
        self.notes.setdefault(key, (message, []))[1].append(line)

    def _count(self, keyword: str) -> None:
        self.counts[keyword] = self.counts.get(keyword, 0) + 1

    def _bucket(self, texture: _Texture) -> _Bucket:
        bucket = self.buckets.get(texture)
        if bucket is None:
            bucket = self.buckets[texture] = _Bucket(texture)
        return bucket

    def _block(self, end: str, opened: str):
        """The keywords of a block up to ``end``, as (token index, word, upper
        case, line); the file ending first is an error that says where the
        block was ``opened``. The caller may move ``tokens.pos`` back between
        keywords: each is read when asked for."""
        tokens = self.tokens
        while True:
            index = tokens.pos
            if tokens.at_end():
                raise self._error(index, f"expected '{end}' ({opened} is not closed), got the "
                                         "end of the file")
            word, line = tokens.take()
            key = word.upper()
            if key == end:
                return
            yield index, word, key, line

    # -- the file -----------------------------------------------------------
    def parse(self) -> "_Parser":
        tokens = self.tokens
        if tokens.at_end():
            raise self._error(0, "expected 'BEGIN_SCENE', got an empty file")
        begin = self._expect("BEGIN_SCENE", "at the start of a Tachyon scene")
        handlers = {
            "RESOLUTION": self._resolution, "CAMERA": self._camera, "BACKGROUND": self._background,
            "LIGHT": self._point_light, "SPOTLIGHT": self._spot_light,
            "DIRECTIONAL_LIGHT": self._directional_light, "TEXDEF": self._texdef,
            "TEXALIAS": self._texalias, "SPHERE": self._sphere, "PLANE": self._plane,
            "RING": self._ring, "CYLINDER": self._cylinder, "FCYLINDER": self._fcylinder,
            "POLYCYLINDER": self._polycylinder, "BOX": self._box, "TRI": self._tri,
            "STRI": self._stri, "VCSTRI": self._vcstri, "VERTEXARRAY": self._vertexarray,
            "FOG": self._fog, "BACKGROUND_GRADIENT": self._background_gradient,
            "OUTFILE": self._outfile, "VERBOSE": self._verbose, "SHADER_MODE": self._shader_mode,
            "SCAPE": self._scape, "TPOLYFILE": self._tpolyfile, "MGFFILE": self._mgffile,
            "SCALARVOL": self._scalarvol,
        }
        for index, word, key, line in self._block("END_SCENE",
                                                  f"the scene begun on line {begin}"):
            handler = handlers.get(key)
            if handler is None:
                raise self._error(index, "expected an object, light, texture or scene keyword "
                                         f"(SPHERE, TRI, LIGHT, TEXDEF, ... or END_SCENE), got "
                                         f"{word!r}")
            handler(line)
        if not tokens.at_end():
            self._note("after END_SCENE", "text after END_SCENE", tokens.lines[tokens.pos])
        if self.camera is None:
            raise self._error(tokens.pos - 1, "expected a CAMERA block; the scene has none")
        return self

    # -- scene settings -----------------------------------------------------
    def _resolution(self, line: int) -> None:
        width = self._integer("RESOLUTION", "width in pixels", 1)
        height = self._integer("RESOLUTION", "height in pixels", 1)
        if max(width, height) > nff.MAX_RESOLUTION:
            raise self._error(self.tokens.pos - 1 - (height <= nff.MAX_RESOLUTION),
                              f"expected a width and height up to {nff.MAX_RESOLUTION} after "
                              f"'RESOLUTION', got {width} {height}")
        self.resolution = (width, height)

    def _background(self, line: int) -> None:
        self.background = tuple(self._numbers("BACKGROUND", 3, "colour r g b"))

    def _camera(self, line: int) -> None:
        if self.camera is not None:
            raise SceneFormatError(self.path, line, "expected one CAMERA block, got a second one "
                                                    f"(the first is on line {self.camera.line})")
        tokens = self.tokens
        cam = _Camera(line)
        seen: dict[str, int] = {}
        vectors = {"CENTER": "camera position x y z", "VIEWDIR": "view direction x y z",
                   "UPDIR": "up direction x y z"}
        scalars = {"ZOOM": "zoom factor", "ASPECTRATIO": "pixel aspect ratio",
                   "FOCALLENGTH": "distance of the image plane", "APERTURE": "lens aperture"}
        for index, word, key, kline in self._block("END_CAMERA",
                                                   f"the CAMERA block on line {line}"):
            if key in seen:
                raise self._error(index, f"expected each camera keyword once, got a second "
                                         f"{key!r} (the first is on line {seen[key]})")
            seen[key] = kline
            if key in vectors:
                setattr(cam, {"CENTER": "center", "VIEWDIR": "view", "UPDIR": "up"}[key],
                        tuple(self._numbers(key, 3, vectors[key])))
            elif key in scalars:
                (value,) = self._numbers(key, 1, scalars[key])
                if key != "APERTURE" and not value > 0:
                    raise self._error(tokens.pos - 1, f"expected a positive number after {key!r}, "
                                                      f"got {value:g}")
                if key == "APERTURE" and value < 0:
                    raise self._error(tokens.pos - 1, f"expected an aperture >= 0, got {value:g}")
                attr = {"ZOOM": "zoom", "ASPECTRATIO": "aspect", "FOCALLENGTH": "focal_length",
                        "APERTURE": "aperture"}[key]
                setattr(cam, attr, value)
            elif key == "ANTIALIASING":
                cam.antialiasing = self._integer(key, "extra rays per pixel", 0)
            elif key == "RAYDEPTH":
                cam.raydepth = self._integer(key, "maximum ray depth", 1)
                if cam.raydepth > MAX_RAYDEPTH:     # info.max_depth must fit Mitsuba's int
                    raise self._error(tokens.pos - 1, f"expected a RAYDEPTH up to "
                                                      f"{MAX_RAYDEPTH}, got {cam.raydepth}")
            elif key == "PROJECTION":
                mode, mline = self._word("a projection after 'PROJECTION'")
                mode = mode.upper()
                if mode == "FISHEYE":
                    self._note("PROJECTION FISHEYE", "PROJECTION FISHEYE (rendered as "
                               "PERSPECTIVE)", mline)
                    mode = "PERSPECTIVE"
                if mode not in ("PERSPECTIVE", "ORTHOGRAPHIC", "PERSPECTIVE_DOF"):
                    raise self._error(tokens.pos - 1, "expected PERSPECTIVE, ORTHOGRAPHIC, "
                                                      "PERSPECTIVE_DOF or FISHEYE after "
                                                      f"'PROJECTION', got {mode!r}")
                cam.projection = mode
            elif key == "FRUSTUM":
                self._numbers(key, 4, "left right bottom top")
                self._note("FRUSTUM", "FRUSTUM (the ZOOM frustum is used)", kline)
            else:
                raise self._error(index, "expected a camera keyword (ZOOM, ASPECTRATIO, "
                                         "ANTIALIASING, RAYDEPTH, CENTER, VIEWDIR, UPDIR, "
                                         "PROJECTION, FOCALLENGTH, APERTURE) or 'END_CAMERA' in "
                                         f"the CAMERA block on line {line}, got {word!r}")
        for key in ("CENTER", "VIEWDIR", "UPDIR"):
            if key not in seen:
                raise self._error(tokens.pos - 1, f"expected {key!r} ({vectors[key]}) in the "
                                                  f"CAMERA block on line {line}")
        view, up = np.asarray(cam.view), np.asarray(cam.up)
        if not np.any(view):
            raise SceneFormatError(self.path, seen["VIEWDIR"], "expected a non-zero VIEWDIR")
        cross = np.linalg.norm(np.cross(up, view))
        if not cross > 1e-9 * np.linalg.norm(view) * np.linalg.norm(up):
            raise SceneFormatError(self.path, seen["UPDIR"], "expected an UPDIR that is not "
                                                             "parallel to VIEWDIR")
        if cam.aspect != 1.0 and cam.projection != "ORTHOGRAPHIC":
            self._note("ASPECTRATIO", f"ASPECTRATIO {cam.aspect:g} (Mitsuba's perspective "
                       "pixels are square; the vertical field is kept)", seen["ASPECTRATIO"])
        self.camera = cam

    def _fog(self, line: int) -> None:
        if self._peek() in ("LINEAR", "EXP", "EXP2", "OFF", "NONE"):
            self.tokens.pos += 1
        self._fields("FOG", line, {"START": (1, "start distance", True),
                                   "END": (1, "end distance", True),
                                   "DENSITY": (1, "density", True),
                                   "COLOR": (3, "fog colour r g b", True)})
        self._note("FOG", "FOG", line)

    def _background_gradient(self, line: int) -> None:
        if self._peek() in ("SKY_SPHERE", "SKY_ORTHO_PLANE"):
            self.tokens.pos += 1
        self._fields("BACKGROUND_GRADIENT", line, {
            "UPDIR": (3, "gradient direction", True), "TOPVAL": (1, "top value", True),
            "BOTTOMVAL": (1, "bottom value", True), "TOPCOLOR": (3, "top colour", True),
            "BOTTOMCOLOR": (3, "bottom colour", True)})
        self._note("BACKGROUND_GRADIENT", "BACKGROUND_GRADIENT", line)

    def _outfile(self, line: int) -> None:
        self._word("an output file name after 'OUTFILE'")
        self._note("OUTFILE", "OUTFILE", line)

    def _verbose(self, line: int) -> None:
        self._integer("VERBOSE", "verbosity", 0)
        self._note("VERBOSE", "VERBOSE", line)

    def _shader_mode(self, line: int) -> None:
        for _ in self._block("END_SHADER_MODE", f"the SHADER_MODE block on line {line}"):
            pass
        self._note("SHADER_MODE", "SHADER_MODE block", line)

    def _skip_object(self, kind: str, line: int, spec: dict, file_after: str | None) -> None:
        """Parse an unsupported object (so that the rest of the file reads
        right), then forget it with a warning."""
        self._fields(kind, line, spec)
        if file_after is not None:
            self._expect(file_after, f"in the {kind} on line {line}")
            self._word(f"a file name after {file_after!r}")
        self._texture_ref(kind, line)
        self._note(kind, kind, line)
        self._count(kind)

    def _scape(self, line: int) -> None:
        self._skip_object("SCAPE", line, {"RES": (2, "grid size m n", True),
                                          "SCALE": (2, "size x y", True),
                                          "CENTER": (3, "centre x y z", True)}, None)

    def _tpolyfile(self, line: int) -> None:
        self._skip_object("TPOLYFILE", line, {"SCALE": (3, "scale x y z", True),
                                              "ROT": (3, "rotation x y z", True),
                                              "CENTER": (3, "centre x y z", True)}, "FILE")

    def _mgffile(self, line: int) -> None:
        self._word("a file name after 'MGFFILE'")
        self._texture_ref("MGFFILE", line)
        self._note("MGFFILE", "MGFFILE", line)
        self._count("MGFFILE")

    def _scalarvol(self, line: int) -> None:
        self._skip_object("SCALARVOL", line, {"MIN": (3, "corner x y z", True),
                                              "MAX": (3, "corner x y z", True),
                                              "DIM": (3, "voxels x y z", True)}, "FILE")

    # -- lights -------------------------------------------------------------
    def _attenuation(self, light: _Light, kind: str, line: int) -> None:
        if self._peek() == "ATTENUATION":
            light.attenuation_line = self.tokens.lines[self.tokens.pos]
            self.tokens.pos += 1
            values = self._fields("ATTENUATION", light.attenuation_line, {
                "CONSTANT": (1, "constant term", True), "LINEAR": (1, "linear term", True),
                "QUADRATIC": (1, "quadratic term", True)})
            att = tuple(values[k][0] for k in ("CONSTANT", "LINEAR", "QUADRATIC"))
            if min(att) < 0 or not sum(att) > 0:
                raise SceneFormatError(self.path, light.attenuation_line,
                                       "expected ATTENUATION terms >= 0 with a positive sum, got "
                                       + " ".join(f"{a:g}" for a in att))
            light.attenuation = att

    def _point_light(self, line: int) -> None:
        values = self._fields("LIGHT", line, {"CENTER": (3, "position x y z", True),
                                              "RAD": (1, "radius", False)})
        light = _Light("LIGHT", line, (1.0, 1.0, 1.0), center=tuple(values["CENTER"]))
        self._attenuation(light, "LIGHT", line)
        light.color = tuple(self._fields("LIGHT", line, {"COLOR": (3, "colour r g b", True)})
                            ["COLOR"])
        self.lights.append(light)
        self._count("LIGHT")

    def _spot_light(self, line: int) -> None:
        values = self._fields("SPOTLIGHT", line, {
            "CENTER": (3, "position x y z", True), "RAD": (1, "radius", False),
            "DIRECTION": (3, "direction x y z", True),
            "FALLOFF_START": (1, "angle in degrees where the falloff starts", True),
            "FALLOFF_END": (1, "angle in degrees where the light ends", True)})
        direction = tuple(values["DIRECTION"])
        if not np.any(direction):
            raise self._error(self.tokens.pos - 1, "expected a non-zero DIRECTION in the "
                                                   f"SPOTLIGHT on line {line}")
        start, end = values["FALLOFF_START"][0], values["FALLOFF_END"][0]
        if not 0 < end <= 180 or not 0 <= start <= end:
            raise self._error(self.tokens.pos - 1, "expected 0 <= FALLOFF_START <= FALLOFF_END "
                                                   f"and 0 < FALLOFF_END <= 180 in the SPOTLIGHT "
                                                   f"on line {line}, got {start:g} and {end:g}")
        light = _Light("SPOTLIGHT", line, (1.0, 1.0, 1.0), center=tuple(values["CENTER"]),
                       direction=direction, falloff=(start, end))
        self._attenuation(light, "SPOTLIGHT", line)
        light.color = tuple(self._fields("SPOTLIGHT", line,
                                         {"COLOR": (3, "colour r g b", True)})["COLOR"])
        self.lights.append(light)
        self._count("SPOTLIGHT")

    def _directional_light(self, line: int) -> None:
        values = self._fields("DIRECTIONAL_LIGHT", line, {
            "DIRECTION": (3, "direction the light travels x y z", True),
            "COLOR": (3, "colour r g b", True)})
        direction = tuple(values["DIRECTION"])
        if not np.any(direction):
            raise self._error(self.tokens.pos - 1, "expected a non-zero DIRECTION in the "
                                                   f"DIRECTIONAL_LIGHT on line {line}")
        self.lights.append(_Light("DIRECTIONAL_LIGHT", line, tuple(values["COLOR"]),
                                  direction=direction))
        self._count("DIRECTIONAL_LIGHT")

    # -- textures -----------------------------------------------------------
    def _texdef(self, line: int) -> None:
        name, _ = self._word("a texture name after 'TEXDEF'")
        self.textures[name] = self._texture_body(line)
        self._count("TEXDEF")

    def _texalias(self, line: int) -> None:
        name, _ = self._word("a new texture name after 'TEXALIAS'")
        old, old_line = self._word(f"the name of a defined texture after 'TEXALIAS {name}'")
        self.textures[name] = self._lookup(old, old_line)
        self._count("TEXALIAS")

    def _lookup(self, name: str, line: int) -> _Texture:
        texture = self.textures.get(name)
        if texture is None:
            # Tachyon: "Undefined texture, using default".
            self._note(f"undefined texture {name}", f"undefined texture {name!r} (Tachyon's "
                       "default texture is used)", line)
            texture = _Texture(line=line)
        return texture

    def _texture_ref(self, kind: str, line: int) -> _Texture:
        """The texture that ends every object: ``TEXTURE body`` or a name."""
        tokens = self.tokens
        index = tokens.pos
        if tokens.at_end():
            raise self._error(index, f"expected a texture ('TEXTURE ...' or a TEXDEF name) for "
                                     f"the {kind} on line {line}, got the end of the file")
        word, wline = tokens.take()
        if word.upper() == "TEXTURE":
            return self._texture_body(wline)
        if word.upper() in KEYWORDS and word not in self.textures:
            raise self._error(index, f"expected a texture ('TEXTURE ...' or a TEXDEF name) for "
                                     f"the {kind} on line {line}, got {word!r}")
        return self._lookup(word, wline)

    def _texture_body(self, line: int) -> _Texture:
        tokens = self.tokens
        spec = {"AMBIENT": "ambient weight", "DIFFUSE": "diffuse weight",
                "SPECULAR": "mirror weight", "OPACITY": "opacity",
                "OUTLINE": "outline weight", "OUTLINE_WIDTH": "outline width"}
        values: dict[str, float] = {}
        phong = (0.0, 100.0, "PLASTIC")
        color = (1.0, 1.0, 1.0)
        while True:
            index = tokens.pos
            if tokens.at_end():
                raise self._error(index, f"expected 'TEXFUNC' to end the texture begun on line "
                                         f"{line}, got the end of the file")
            word, wline = tokens.take()
            key = word.upper()
            if key == "TEXFUNC":
                break
            if key in spec:
                values[key] = self._numbers(key, 1, spec[key])[0]
            elif key == "COLOR":
                color = tuple(self._numbers(key, 3, "colour r g b"))
            elif key == "PHONG":
                kind, _ = self._word("PLASTIC or METAL after 'PHONG'")
                if kind.upper() not in ("PLASTIC", "METAL"):
                    raise self._error(tokens.pos - 1, "expected PLASTIC or METAL after 'PHONG', "
                                                      f"got {kind!r}")
                (weight,) = self._numbers(f"PHONG {kind}", 1, "highlight weight")
                self._expect("PHONG_SIZE", f"after 'PHONG {kind} {weight:g}'")
                (size,) = self._numbers("PHONG_SIZE", 1, "highlight exponent")
                phong = (weight, size, kind.upper())
            elif key == "TRANSMODE":
                self._word("a mode after 'TRANSMODE'")
                self.terms.setdefault("TRANSMODE", []).append(wline)
            else:
                raise self._error(index, "expected a texture keyword (AMBIENT, DIFFUSE, SPECULAR, "
                                         "OPACITY, PHONG, COLOR) or 'TEXFUNC' in the texture "
                                         f"begun on line {line}, got {word!r}")
        func_line = tokens.lines[tokens.pos - 1]
        func = self._integer("TEXFUNC", "texture function", 0)
        image = None
        extra: dict[str, tuple] = {}
        if func >= 7:
            name, name_line = self._word(f"an image file name after 'TEXFUNC {func}'")
            image = self._image(name, name_line, load=func <= 9)
        if func != 0:
            extra = {k: tuple(v) for k, v in self._fields(f"TEXFUNC {func}", func_line, {
                "CENTER": (3, "texture centre x y z", True),
                "ROTATE": (3, "texture rotation (offsets) x y z", True),
                "SCALE": (3, "texture scale x y z", True),
                "UAXIS": (3, "u axis x y z", func == 9),
                "VAXIS": (3, "v axis x y z", func == 9),
                "WAXIS": (3, "w axis x y z", False)}).items()}
        if func == 4:
            self.terms.setdefault("TEXFUNC 4 (wood)", []).append(func_line)
        elif func not in (0, 1, 7, 8, 9):
            name = _TEXFUNC_NAMES.get(func, "unknown texture function")
            self._note(f"TEXFUNC {func}", f"TEXFUNC {func} ({name}; the material colour is used "
                       "instead)", func_line)
        # Missing fields: Tachyon's default texture, except AMBIENT (0).
        ambient = values.get("AMBIENT", 0.0)
        if ambient != 0:
            self.terms.setdefault("AMBIENT", []).append(line)
        if phong[0] != 0:
            self.terms.setdefault("PHONG", []).append(line)
        if values.get("OUTLINE", 0.0) != 0:
            self.terms.setdefault("OUTLINE", []).append(line)
        return _Texture(
            ambient=ambient, diffuse=values.get("DIFFUSE", 0.9),
            specular=values.get("SPECULAR", 0.0), opacity=values.get("OPACITY", 1.0),
            phong=phong[0], phong_size=phong[1], phong_type=phong[2], color=color, func=func,
            image=image, center=extra.get("CENTER", (0.0, 0.0, 0.0)),
            rotate=extra.get("ROTATE", (0.0, 0.0, 0.0)), scale=extra.get("SCALE", (1.0, 1.0, 1.0)),
            uaxis=extra.get("UAXIS", (1.0, 0.0, 0.0)), vaxis=extra.get("VAXIS", (0.0, 1.0, 0.0)),
            line=line)

    def _image(self, name: str, line: int, load: bool) -> str:
        """Resolve an image file name (relative to the scene file) and load
        it once; a missing or unreadable file raises with the line."""
        path = name if os.path.isabs(name) else os.path.join(self.folder, name)
        path = os.path.normpath(path)
        if load and path not in self.images:
            try:
                self.images[path] = read_ppm(path)
            except FileNotFoundError:
                raise SceneFormatError(self.path, line, f"expected an image file {name!r} "
                                                        f"(looked for {path}), got no such file")
            except (OSError, ValueError) as exc:
                raise SceneFormatError(self.path, line, f"expected a PPM image (P6 or P3) in "
                                                        f"{name!r}, got {exc}") from None
        return path

    # -- objects ------------------------------------------------------------
    def _sphere(self, line: int) -> None:
        values = self._fields("SPHERE", line, {"CENTER": (3, "centre x y z", True),
                                               "RAD": (1, "radius", True)})
        texture = self._texture_ref("SPHERE", line)
        self._bucket(texture).spheres.setdefault("SPHERE", []).extend(
            values["CENTER"] + values["RAD"])
        self._count("SPHERE")

    def _plane(self, line: int) -> None:
        values = self._fields("PLANE", line, {"CENTER": (3, "a point x y z", True),
                                              "NORMAL": (3, "normal x y z", True)})
        texture = self._texture_ref("PLANE", line)
        self._bucket(texture).planes.extend(values["CENTER"] + values["NORMAL"])
        self._count("PLANE")

    def _ring(self, line: int) -> None:
        values = self._fields("RING", line, {"CENTER": (3, "centre x y z", True),
                                             "NORMAL": (3, "normal x y z", True),
                                             "INNER": (1, "inner radius", True),
                                             "OUTER": (1, "outer radius", True)})
        texture = self._texture_ref("RING", line)
        self._bucket(texture).rings.extend(values["CENTER"] + values["NORMAL"] + values["INNER"]
                                           + values["OUTER"])
        self._count("RING")

    def _cylinder(self, line: int) -> None:
        values = self._fields("CYLINDER", line, {"CENTER": (3, "a point on the axis x y z", True),
                                                 "AXIS": (3, "axis direction x y z", True),
                                                 "RAD": (1, "radius", True)})
        texture = self._texture_ref("CYLINDER", line)
        self._bucket(texture).cylinders.extend(values["CENTER"] + values["AXIS"] + values["RAD"])
        self._count("CYLINDER")

    def _fcylinder(self, line: int) -> None:
        values = self._fields("FCYLINDER", line, {"BASE": (3, "base centre x y z", True),
                                                  "APEX": (3, "apex centre x y z", True),
                                                  "RAD": (1, "radius", True)})
        texture = self._texture_ref("FCYLINDER", line)
        r = values["RAD"]
        self._bucket(texture).cones.setdefault("FCYLINDER", []).extend(
            values["BASE"] + r + values["APEX"] + r)
        self._count("FCYLINDER")

    def _polycylinder(self, line: int) -> None:
        self._expect("POINTS", f"in the POLYCYLINDER on line {line}")
        n = self._integer("POINTS", "number of points", 1)
        points = self._numbers(f"POINTS {n}", 3 * n, f"{n} points x y z")
        (r,) = self._fields("POLYCYLINDER", line, {"RAD": (1, "radius", True)})["RAD"]
        texture = self._texture_ref("POLYCYLINDER", line)
        bucket = self._bucket(texture)
        p = np.asarray(points).reshape(-1, 3)
        spheres = np.concatenate([p, np.full((n, 1), r)], axis=1)
        bucket.spheres.setdefault("POLYCYLINDER", []).extend(spheres.ravel().tolist())
        if n > 1:
            cones = np.concatenate([p[:-1], np.full((n - 1, 1), r), p[1:],
                                    np.full((n - 1, 1), r)], axis=1)
            bucket.cones.setdefault("POLYCYLINDER", []).extend(cones.ravel().tolist())
        self._count("POLYCYLINDER")

    def _box(self, line: int) -> None:
        values = self._fields("BOX", line, {"MIN": (3, "corner x y z", True),
                                            "MAX": (3, "opposite corner x y z", True)})
        texture = self._texture_ref("BOX", line)
        self._bucket(texture).boxes.extend(values["MIN"] + values["MAX"])
        self._count("BOX")

    _VERTS = {"V0": (3, "vertex x y z", True), "V1": (3, "vertex x y z", True),
              "V2": (3, "vertex x y z", True)}
    _NORMS = {"N0": (3, "normal x y z", True), "N1": (3, "normal x y z", True),
              "N2": (3, "normal x y z", True)}

    def _tri(self, line: int) -> None:
        values = self._fields("TRI", line, self._VERTS)
        texture = self._texture_ref("TRI", line)
        self._bucket(texture).polygons.setdefault(("TRI", False), []).extend(
            values["V0"] + values["V1"] + values["V2"])
        self._count("TRI")

    def _stri(self, line: int, kind: str = "STRI") -> None:
        spec = {**self._VERTS, **self._NORMS}
        if kind == "VCSTRI":
            spec.update({"C0": (3, "colour r g b", True), "C1": (3, "colour r g b", True),
                         "C2": (3, "colour r g b", True)})
        values = self._fields(kind, line, spec)
        texture = self._texture_ref(kind, line)
        self._bucket(texture).polygons.setdefault((kind, True), []).extend(
            values["V0"] + values["N0"] + values["V1"] + values["N1"] + values["V2"]
            + values["N2"])
        self._count(kind)

    def _vcstri(self, line: int) -> None:
        self._stri(line, "VCSTRI")
        self._note("VCSTRI colours", "VCSTRI vertex colours (the texture colour is used)", line)

    def _vertexarray(self, line: int) -> None:
        tokens = self.tokens
        self._expect("NUMVERTS", f"in the VERTEXARRAY on line {line}")
        n = self._integer("NUMVERTS", "number of vertices", 1)
        self._expect("COORDS", f"in the VERTEXARRAY on line {line}")
        coords = np.asarray(self._numbers("COORDS", 3 * n, f"{n} vertices x y z")).reshape(-1, 3)
        normals = None
        texture = None
        faces: list[np.ndarray] = []
        for index, word, key, wline in self._block("END_VERTEXARRAY",
                                                   f"the VERTEXARRAY on line {line}"):
            if key == "NORMALS":
                normals = np.asarray(self._numbers(key, 3 * n, f"{n} normals x y z")).reshape(-1, 3)
            elif key == "COLORS":
                self._numbers(key, 3 * n, f"{n} colours r g b")
                self._note("VERTEXARRAY COLORS", "VERTEXARRAY COLORS (the texture colour is "
                           "used)", wline)
            elif key in ("TRIMESH", "TRISTRIP"):
                if key == "TRIMESH":
                    m = self._integer(key, "number of triangles", 0)
                    count = 3 * m
                else:
                    m = self._integer(key, "number of strip vertices", 3)
                    count = m
                start = tokens.pos
                idx = self._numbers(f"{key} {m}", count, "vertex indices")
                idx = np.asarray(idx)
                bad = np.flatnonzero((idx != np.floor(idx)) | (idx < 0) | (idx >= n))
                if bad.size:
                    at = start + int(bad[0])
                    raise self._error(at, f"expected vertex indices 0..{n - 1} after {key!r}, "
                                          f"got {tokens.tokens[at]!r}")
                idx = idx.astype(np.int64)
                if key == "TRIMESH":
                    faces.append(idx.reshape(-1, 3))
                else:
                    k = np.arange(m - 2)
                    tri = np.stack([idx[k], idx[k + 1], idx[k + 2]], axis=1)
                    odd = (k % 2) == 1                      # keep the winding of the strip
                    tri[odd] = tri[odd][:, [1, 0, 2]]
                    faces.append(tri)
            elif key == "TEXTURE" or (key not in KEYWORDS or word in self.textures):
                tokens.pos = index
                texture = self._texture_ref("VERTEXARRAY", line)
            else:
                raise self._error(index, "expected NORMALS, COLORS, TRIMESH, TRISTRIP, a texture "
                                         f"or 'END_VERTEXARRAY' in the VERTEXARRAY on line {line}, "
                                         f"got {word!r}")
        if texture is None:
            texture = self._lookup("(none)", line)
        self._count("VERTEXARRAY")
        if not faces:
            return
        tri = np.concatenate(faces)
        bucket = self._bucket(texture)
        if normals is None:
            bucket.polygons.setdefault(("VERTEXARRAY", False), []).extend(
                coords[tri].ravel().tolist())
        else:
            both = np.concatenate([coords[tri], normals[tri]], axis=2)       # (F, 3, 6)
            bucket.polygons.setdefault(("VERTEXARRAY", True), []).extend(both.ravel().tolist())


# --------------------------------------------------------------------------
# PPM images
# --------------------------------------------------------------------------

_WHITESPACE = b" \t\r\n\v\f"


def read_ppm(path: str | os.PathLike) -> np.ndarray:
    """An RGB image (height, width, 3) as float32 in 0..1 from a PPM file,
    binary (``P6``, 8 or 16 bits) or ASCII (``P3``); raises ``ValueError``
    saying what is wrong (``OSError`` if it cannot be read). Rows come in
    file order (the first row is the top of the image, at v = 0 in both
    Tachyon and Mitsuba). Values are used as they are (no sRGB decoding),
    as Tachyon does."""
    with open(path, "rb") as f:
        data = f.read()
    magic = data[:2]
    if magic not in (b"P6", b"P3"):
        raise ValueError(f"a file starting with {magic!r}, not 'P6' or 'P3'")
    fields: list[int] = []
    pos = 2
    while len(fields) < 3:
        while pos < len(data) and data[pos] in _WHITESPACE:
            pos += 1
        if pos < len(data) and data[pos] == ord("#"):
            end = data.find(b"\n", pos)
            pos = len(data) if end < 0 else end + 1
            continue
        start = pos
        while pos < len(data) and data[pos] not in _WHITESPACE and data[pos] != ord("#"):
            pos += 1
        token = data[start:pos]
        if not token:
            raise ValueError("a header that ends before width, height and maximum value")
        if not token.isdigit() or int(token) < 1:
            raise ValueError(f"a header with {token.decode('latin-1')!r} where a positive "
                             "integer belongs")
        fields.append(int(token))
    width, height, maxval = fields
    if maxval > 65535:
        raise ValueError(f"a maximum value of {maxval} (at most 65535)")
    count = width * height * 3
    if magic == b"P6":
        pos += 1                                   # exactly one whitespace byte
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        need = count * dtype.itemsize
        if len(data) - pos < need:
            raise ValueError(f"truncated pixel data ({len(data) - pos} of {need} bytes)")
        values = np.frombuffer(data, dtype=dtype, count=count, offset=pos)
    else:
        text = b"\n".join(l.split(b"#", 1)[0] for l in data[pos:].split(b"\n"))
        words = text.split()
        if len(words) < count:
            raise ValueError(f"truncated pixel data ({len(words)} of {count} values)")
        try:
            values = np.array([int(w) for w in words[:count]], dtype=np.int64)
        except ValueError:
            raise ValueError("pixel data that is not all integers") from None
        if values.min() < 0:
            raise ValueError("negative pixel values")
    if values.max() > maxval:
        raise ValueError(f"pixel values above the maximum value {maxval}")
    return (values.astype(np.float32) / np.float32(maxval)).reshape(height, width, 3)


# --------------------------------------------------------------------------
# Geometry (numpy, float64)
# --------------------------------------------------------------------------

def _basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normals (k, 3) and two unit vectors u, v with u x v = n."""
    n, _ = nff._unit(normal)
    helper = np.where((np.abs(n[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    u, _ = nff._unit(np.cross(helper, n))
    v = np.cross(n, u)
    return n, u, v


def _flat_piece(positions: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> nff._Piece:
    return nff._Piece(positions, faces, None, normals)


def ring_piece(flat: list[float], segments: int) -> tuple[nff._Piece | None, int]:
    """Flat annuli (centre, normal, inner, outer) with ``segments`` facets,
    facing their normal; an inner radius of 0 gives a disc. Degenerate: a
    zero normal or an outer radius not above the inner one."""
    data = np.asarray(flat, dtype=np.float64).reshape(-1, 8)
    centre, normal = data[:, 0:3], data[:, 3:6]
    inner, outer = np.maximum(data[:, 6], 0.0), data[:, 7]
    keep = (np.linalg.norm(normal, axis=1) > 0) & (outer > inner) & (outer > 0)
    dropped = int(np.count_nonzero(~keep))
    if not keep.any():
        return None, dropped
    centre, normal, inner, outer = centre[keep], normal[keep], inner[keep], outer[keep]
    n, u, v = _basis(normal)
    k, s = len(centre), segments
    angle = 2 * np.pi * np.arange(s) / s
    radial = (np.cos(angle)[None, :, None] * u[:, None, :]
              + np.sin(angle)[None, :, None] * v[:, None, :])          # (k, s, 3)
    ring_out = centre[:, None, :] + outer[:, None, None] * radial
    ring_in = centre[:, None, :] + inner[:, None, None] * radial
    positions = np.concatenate([ring_out, ring_in], axis=1)            # (k, 2s, 3)
    j = np.arange(s)
    j1 = (j + 1) % s
    quads = np.concatenate([np.stack([j, j1, s + j1], 1), np.stack([j, s + j1, s + j], 1)])
    faces = (np.arange(k)[:, None, None] * 2 * s + quads[None]).reshape(-1, 3)
    positions = positions.reshape(-1, 3)
    faces = nff._drop_flat_faces(positions, faces)         # a disc's inner triangles
    return _flat_piece(positions, faces, np.repeat(n, 2 * s, axis=0)), dropped


def plane_piece(flat: list[float], half: float) -> tuple[nff._Piece | None, int]:
    """Squares of half side ``half`` through the planes' points, facing
    their normals (two triangles each). Degenerate: a zero normal."""
    data = np.asarray(flat, dtype=np.float64).reshape(-1, 6)
    keep = np.linalg.norm(data[:, 3:6], axis=1) > 0
    dropped = int(np.count_nonzero(~keep))
    if not keep.any():
        return None, dropped
    centre = data[keep, 0:3]
    n, u, v = _basis(data[keep, 3:6])
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64) * half
    positions = (centre[:, None, :] + corners[None, :, 0:1] * u[:, None, :]
                 + corners[None, :, 1:2] * v[:, None, :]).reshape(-1, 3)
    faces = (np.arange(len(centre))[:, None, None] * 4
             + np.array([[0, 1, 2], [0, 2, 3]])[None]).reshape(-1, 3)
    return _flat_piece(positions, faces, np.repeat(n, 4, axis=0)), dropped


def box_piece(flat: list[float]) -> tuple[nff._Piece | None, int]:
    """Axis-aligned boxes (min, max; the corners may come in any order) as
    12 outward-facing triangles each, every face with its own 4 vertices
    (flat shading). Degenerate: a zero extent along an axis."""
    data = np.asarray(flat, dtype=np.float64).reshape(-1, 6)
    low = np.minimum(data[:, 0:3], data[:, 3:6])
    high = np.maximum(data[:, 0:3], data[:, 3:6])
    keep = np.all(high > low, axis=1)
    dropped = int(np.count_nonzero(~keep))
    if not keep.any():
        return None, dropped
    low, high = low[keep], high[keep]
    # Faces as corner bit patterns (x, y, z bits: 0 = low, 1 = high),
    # counter-clockwise seen from outside.
    quads = [((0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0), (0, 0, -1)),
             ((0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1), (0, 0, 1)),
             ((0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1), (0, -1, 0)),
             ((0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0), (0, 1, 0)),
             ((0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0), (-1, 0, 0)),
             ((1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1), (1, 0, 0))]
    bits = np.array([q[:4] for q in quads], dtype=np.float64).reshape(-1, 3)     # (24, 3)
    positions = (low[:, None, :] + bits[None] * (high - low)[:, None, :]).reshape(-1, 3)
    normals = np.tile(np.repeat(np.array([q[4] for q in quads], dtype=np.float64), 4, axis=0),
                      (len(low), 1))
    quad = np.array([[0, 1, 2], [0, 2, 3]])
    one = (np.arange(6)[:, None, None] * 4 + quad[None]).reshape(-1, 3)           # (12, 3)
    faces = (np.arange(len(low))[:, None, None] * 24 + one[None]).reshape(-1, 3)
    return _flat_piece(positions, faces, normals), dropped


def _sphere_piece(rows: np.ndarray, segments: int) -> nff._Piece:
    """Spheres (k, 4) as UV-sphere meshes with smooth normals (for spheres
    whose texture Mitsuba's sphere uv cannot carry). Pole axis: y."""
    stacks, slices = segments, 2 * segments
    theta = np.pi * np.arange(stacks + 1) / stacks                    # from -y to +y
    phi = 2 * np.pi * np.arange(slices) / slices
    unit = np.stack([np.sin(theta)[:, None] * np.cos(phi)[None, :],
                     -np.cos(theta)[:, None] * np.ones_like(phi)[None, :],
                     np.sin(theta)[:, None] * np.sin(phi)[None, :]], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(stacks), np.arange(slices), indexing="ij")
    a = i * slices + j
    b = i * slices + (j + 1) % slices
    c = (i + 1) * slices + (j + 1) % slices
    d = (i + 1) * slices + j
    one = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3),
                          np.stack([a, d, c], -1).reshape(-1, 3)])
    one = nff._drop_flat_faces(unit, one)                              # pole slivers
    k, per = len(rows), len(unit)
    positions = (rows[:, None, :3] + np.abs(rows[:, None, 3:4]) * unit[None]).reshape(-1, 3)
    normals = np.tile(unit, (k, 1))
    faces = (np.arange(k)[:, None, None] * per + one[None]).reshape(-1, 3)
    return nff._Piece(positions, faces, normals, normals)


def _texcoords(texture: _Texture, positions: np.ndarray, faces: np.ndarray,
               normals: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None,
                                                    np.ndarray]:
    """Texture coordinates for a mesh of ``texture``'s material, by
    Tachyon's own mapping (texture.c), before its SCALE and ROTATE (those
    are the bitmap's ``to_uv``). Spherical and cylindrical maps get their
    own vertices per face so that the seam can be unwrapped face by face.
    Returns (positions, faces, normals, uv)."""
    mapping = texture.mapping
    if mapping in ("sphere", "cylinder"):
        flat = faces.ravel()
        positions = positions[flat]
        normals = None if normals is None else normals[flat]
        faces = np.arange(len(flat), dtype=faces.dtype).reshape(-1, 3)
    p = positions - np.asarray(texture.center)
    if mapping == "plane":
        uv = np.stack([p @ np.asarray(texture.uaxis), p @ np.asarray(texture.vaxis)], axis=1)
    elif mapping in ("sphere", "cylinder"):
        u = (np.arctan2(p[:, 2], p[:, 0]) / (2 * np.pi)) % 1.0
        if mapping == "sphere":
            r = np.linalg.norm(p, axis=1)
            v = np.arccos(np.clip(-p[:, 1] / np.where(r > 0, r, 1.0), -1.0, 1.0)) / np.pi
        else:
            v = p[:, 1]
        uu = u[faces]
        wrap = (uu.max(axis=1) - uu.min(axis=1)) > 0.5
        uu[wrap] = np.where(uu[wrap] < 0.5, uu[wrap] + 1.0, uu[wrap])
        u = uu.ravel()                                  # faces are arange: same order
        uv = np.stack([u, v], axis=1)
    else:                                               # checker: see _checker_texture
        if normals is None:
            a, b, c = (positions[faces[:, i]] for i in range(3))
            face_n = np.cross(b - a, c - a)
            normals = np.zeros_like(positions)
            normals[faces.ravel()] = np.repeat(face_n, 3, axis=0)
            normals_out = None
        else:
            normals_out = normals
        drop = np.abs(normals).argmax(axis=1)
        rows = np.arange(len(p))
        pa, pb, pc = p[rows, (drop + 1) % 3], p[rows, (drop + 2) % 3], p[rows, drop]
        parity = np.floor(3 * pc + 0.5) % 2
        uv = np.stack([(3 * pa + 0.5) / 2 + 0.5 * parity, (3 * pb + 0.5) / 2], axis=1)
        normals = normals_out
    return positions, faces, normals, uv


# --------------------------------------------------------------------------
# Mitsuba mapping
# --------------------------------------------------------------------------

def material_to_bsdf(color, diffuse: float, specular: float, opacity: float,
                     texture: Callable[[float], dict] | None = None,
                     phong: tuple = (0.0, 100.0, "PLASTIC"), ambient: float = 0.0,
                     portable: bool = False) -> dict:
    """A Mitsuba BSDF dict for a Tachyon texture.

    Tachyon's shader (README of the example scenes) is a sum:
    ``C*(Kd*direct light + Ka) + phong highlight + Ks*trace(mirror ray) +
    (1 - opacity)*trace(same direction)``. By default it is timebound's
    ``classic`` BSDF (:mod:`timebound.classic`) with these terms: diffuse
    reflectance ``Kd*C`` (or the texture ``texture(Kd)``, a Mitsuba texture
    dict with values ``colour * scale``), an untinted mirror ``Ks`` and a
    straight-through transmission ``T = 1 - opacity`` (no refraction, no
    Fresnel term), normalised as Tachyon does not: with ``W = Kd + Ks + T``
    plus the most the highlight reflects (``2 w / (n + 1)``) above 1, each
    weight is divided by ``W``, so that no surface reflects more than it
    receives (a path tracer needs that; Tachyon stops at RAYDEPTH).
    ``phong = (weight, exponent, PLASTIC|METAL)`` is the Phong highlight,
    white for PLASTIC and tinted by the colour for METAL, as Tachyon's; and
    ``ambient`` is ``Ka``: the flat term ``Ka*C`` that
    ``style="whitted"`` adds.

    ``portable=True`` builds it from Mitsuba's own plugins instead (no
    highlight, no ambient; :func:`portable_bsdf`).
    """
    if portable:
        return portable_bsdf(color, diffuse, specular, opacity, texture)
    kd, ks = max(float(diffuse), 0.0), max(float(specular), 0.0)
    t = min(max(1.0 - float(opacity), 0.0), 1.0)
    weight, exponent, kind = phong
    weight, exponent = max(float(weight), 0.0), max(float(exponent), 1.0)
    norm = max(kd + ks + t + classic.highlight_albedo(weight, exponent), 1.0)

    def coloured(scale: float):
        if texture is not None:
            return texture(scale)
        return {"type": "rgb", "value": [min(max(float(c), 0.0), 1.0) * scale for c in color]}

    bsdf = {"type": "classic", "diffuse_reflectance": coloured(kd / norm)}
    if ks > 0:
        bsdf["specular_reflectance"] = ks / norm
    if t > 0:
        bsdf["specular_transmittance"] = t / norm
    if weight > 0:
        highlight = weight / norm
        bsdf.update(highlight_reflectance=coloured(highlight) if kind == "METAL" else highlight,
                    exponent=exponent)
    if ambient > 0:
        bsdf["ambient"] = coloured(float(ambient))
    return bsdf


def portable_bsdf(color, diffuse: float, specular: float, opacity: float,
                  texture: Callable[[float], dict] | None = None) -> dict:
    """A Tachyon texture from Mitsuba's standard plugins only.

    Each term of Tachyon's shader but the highlight and the ambient is one lobe, with weights ``w = (Kd, Ks, T)``,
    ``T = 1 - opacity`` (negative ones read as 0):

    * diffuse: ``diffuse`` with reflectance ``C`` (clamped to 0..1), or the
      texture ``texture(scale)`` (a Mitsuba texture dict with values
      ``colour * scale``; image maps and the checker),
    * mirror: ``conductor`` with ``material = "none"``, untinted,
    * transmission: the ``null`` BSDF: the ray goes on unchanged, with no
      refraction and no Fresnel term, exactly Tachyon's straight-through
      ray. A ``dielectric`` with ``int_ior = ext_ior = 1`` is not an
      option: Mitsuba rejects equal indices, and a dielectric is no "null"
      interaction, so shadow rays could not see through it. The ``null``
      lobe inside a ``blendbsdf`` is still sampled with probability equal
      to its weight, so the estimate stays unbiased; and integrators that
      follow null interactions for shadow rays (``volpath``) then attenuate
      them by ``T``, which is Tachyon's filtered shadow. (``path`` treats
      the surface as opaque for shadow rays: shadows of transparent objects
      are black there.)

    The weights are normalised as in :func:`nff.portable_bsdf`: with
    ``W = Kd + Ks + T``, each term weighs exactly ``w_i`` while ``W <= 1``
    (the rest is absorbed) and ``w_i / W`` above 1, so no surface reflects
    more than it receives. The reflective lobes are built by
    ``nff.portable_bsdf`` (``twosided`` diffuse + mirror, weights
    ``Kd : Ks``, albedo scaled to what is left after the transmission) and
    blended with ``null`` at weight ``T / max(W, 1)``.

    AMBIENT and PHONG have no counterpart here.
    """
    kd, ks = max(float(diffuse), 0.0), max(float(specular), 0.0)
    t = min(max(1.0 - float(opacity), 0.0), 1.0)
    norm = max(kd + ks + t, 1.0)
    null_weight = t / norm
    if null_weight >= 1.0:
        return {"type": "null"}
    reflective_total = kd + ks
    # Albedo of the reflective part so that, after the blend with null,
    # diffuse and mirror weigh kd / norm and ks / norm.
    albedo = (reflective_total / norm) / (1.0 - null_weight)
    k = albedo / reflective_total if reflective_total > 0 else 0.0
    base = (1.0, 1.0, 1.0) if texture is not None else color
    reflective = nff.portable_bsdf(base, kd * k, ks * k, 0.0, 1.0)
    if texture is not None and kd > 0:
        _retexture(reflective, texture)
    if null_weight == 0:
        return reflective
    return nff._blend([(1.0 - null_weight, reflective), (null_weight, {"type": "null"})])


def _retexture(bsdf: dict, texture: Callable[[float], dict]) -> None:
    """Replace the (white, scaled) rgb reflectance of the diffuse lobe in a
    BSDF dict by the texture scaled the same way."""
    for value in bsdf.values():
        if isinstance(value, dict):
            if value.get("type") == "diffuse":
                scale = value["reflectance"]["value"][0]
                value["reflectance"] = texture(scale)
            else:
                _retexture(value, texture)


def _texture_factory(texture: _Texture, images: dict,
                     portable: bool = False) -> Callable[[float], dict] | None:
    """``scale -> Mitsuba texture dict`` for textured materials; None for a
    constant colour (and for wood with ``portable``: Mitsuba has none)."""
    mapping = texture.mapping
    if mapping == "wood":
        if portable:
            return None

        def wood(scale: float) -> dict:
            return {"type": "tachyon_wood", "center": list(texture.center),
                    "scale": list(texture.scale), "weight": float(scale)}
        return wood
    if mapping == "checker":
        def checker(scale: float) -> dict:
            # color0 where both uv halves agree, i.e. Tachyon's even cells
            # (see _texcoords).
            return {"type": "checkerboard",
                    "color0": {"type": "rgb", "value": [c * scale for c in CHECKER_EVEN]},
                    "color1": {"type": "rgb", "value": [c * scale for c in CHECKER_ODD]}}
        return checker
    if mapping in ("sphere", "cylinder", "plane"):
        image = images[texture.image]
        (sx, sy, _), (rx, ry, _) = texture.scale, texture.rotate
        to_uv = mi.ScalarTransform3f([[sx, 0.0, rx], [0.0, sy, ry], [0.0, 0.0, 1.0]])

        def bitmap(scale: float) -> dict:
            data = np.ascontiguousarray(image * np.float32(scale), dtype=np.float32)
            return {"type": "bitmap", "bitmap": mi.Bitmap(data), "raw": True,
                    "filter_type": "bilinear", "wrap_mode": "repeat", "to_uv": to_uv}
        return bitmap
    return None


def classic_light(light) -> dict:
    """A ``classic_light`` for a Tachyon LIGHT or SPOTLIGHT: exactly Tachyon's
    ``colour * atten`` on a surface facing it, ``atten = 1 / (c + l*d +
    q*d^2)`` (1 without ATTENUATION), with the irradiance ``pi * colour``
    that a diffuse BSDF's ``1/pi`` turns back into Tachyon's ``Kd*C*colour*N.L``;
    a spot's FALLOFF_START / FALLOFF_END as its beam width and cutoff."""
    c, l, q = (float(a) for a in light.attenuation)
    emitter = {"type": "classic_light", "position": list(light.center),
               "irradiance": {"type": "rgb", "value": [math.pi * float(x) for x in light.color]},
               "constant": c, "linear": l, "quadratic": q}
    if light.kind == "SPOTLIGHT":
        emitter.update(direction=[float(x) for x in light.direction],
                       beam_width=float(light.falloff[0]), cutoff_angle=float(light.falloff[1]))
    return emitter


def light_intensity(color, distance: float, attenuation=(1.0, 0.0, 0.0)) -> tuple[list[float],
                                                                                 bool]:
    """Radiant intensity (W/sr, rgb) of a point or spot light for Tachyon's
    ``light_colour`` and ``ATTENUATION`` (constant c, linear l, quadratic q);
    and whether that is exact.

    Tachyon lights a diffuse surface with ``Kd*C * colour * N.L * atten``,
    ``atten = 1 / (c + l*d + q*d^2)`` (1 without ATTENUATION). Mitsuba's
    point light falls off as ``1/d^2`` and a diffuse surface returns
    ``albedo/pi`` of its irradiance, so:

    * ``c = l = 0`` (pure quadratic): ``I = pi * colour / q``, exact at every
      distance;
    * otherwise ``I = pi * d^2 * colour / (c + l*d + q*d^2)`` with ``d`` the
      light's distance to the reference point (the centre of the finite
      geometry), as :func:`nff.light_intensity` does for NFF: Tachyon's
      brightness there, brighter nearer the light and darker farther away,
      which no Mitsuba point light can avoid. Tachyon's usual lights (no
      ATTENUATION) are of this kind; a linear term is reported as not
      expressible.
    """
    c, l, q = (float(a) for a in attenuation)
    if c == 0 and l == 0:
        factor, exact = math.pi / q, True
    else:
        factor = math.pi * distance * distance / (c + l * distance + q * distance * distance)
        exact = False
    return [factor * float(x) for x in color], exact


def camera_to_sensor(cam: _Camera, width: int, height: int, near_clip: float,
                     far_clip: float) -> tuple[dict, float | None]:
    """A Mitsuba sensor for a Tachyon camera; and its vertical field of view.

    Tachyon's image plane (camera.c) lies ``FOCALLENGTH`` (1 unless set) in
    front of the eye and is ``1/ZOOM`` high and ``(width/height) /
    ASPECTRATIO / ZOOM`` wide, so ``fov_y = 2 atan(0.5 / (ZOOM *
    FOCALLENGTH))``: ZOOM 1 spans 53.13 degrees (not 90) vertically, and
    horizontally on a square image. (Tachyon's API function
    ``rt_camera_vfov`` assumes ``zoom = 1 / tan(vfov / 2)``, i.e. 90 degrees
    for ZOOM 1, but the renders follow the image-plane code.) Checked
    against Tachyon's own renders of its example scenes:
    rendered at 64x64, the silhouette of teapot.dat (ZOOM 1.20711) overlaps
    the reference's by 0.965 (intersection over union) with this field of
    view, by 0.26 with the 90-degree reading and by 0.81 mirrored; in
    2balls.dat the light drawn at (4, 1.5, 3) sits where a half-height of
    0.5 at distance 1 puts it. The frame: ``right = UPDIR x VIEWDIR``,
    ``up = VIEWDIR x right`` (UPDIR is orthogonalised). That frame is
    mirrored with respect to Mitsuba's ``look_at`` (whose image right is
    ``VIEWDIR x UPDIR``), so ``to_world = look_at(...) * scale(-1, 1, 1)``:
    an orthogonal matrix with determinant -1, which keeps +x of a camera
    looking down +z with +y up on the image's right, as in Tachyon.

    * ``PERSPECTIVE`` -> ``perspective`` with ``fov_axis = "y"``.
      ``ASPECTRATIO`` other than 1 (non-square pixels) cannot be expressed:
      the vertical field is kept (the reader warns).
    * ``ORTHOGRAPHIC`` -> ``orthographic``: the plane of the eye, ``1/ZOOM``
      high, exactly (also for any ASPECTRATIO), via the scale of to_world.
    * ``PERSPECTIVE_DOF`` with ``APERTURE > 0`` -> ``thinlens``: focus at
      ``FOCALLENGTH`` (Tachyon's image plane is the plane in focus), lens
      radius ``APERTURE * image-plane width / 2`` (Tachyon jitters the eye
      by ``APERTURE`` times the plane's width in [-1/2, 1/2]; Mitsuba's lens
      is a disc). Without aperture it is a pinhole, a ``perspective``.
    """
    view = np.asarray(cam.view, dtype=np.float64)
    view = view / np.linalg.norm(view)
    frame = mi.ScalarTransform4f().look_at(origin=list(cam.center),
                                           target=list(np.asarray(cam.center) + view),
                                           up=list(cam.up))
    film = {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
            "rfilter": {"type": "box"}}
    sampler = {"type": "independent", "sample_count": SAMPLE_COUNT}
    plane_height = 1.0 / cam.zoom
    plane_width = (width / height) / cam.aspect / cam.zoom
    if cam.projection == "ORTHOGRAPHIC":
        sx = plane_width / 2
        sy = plane_height / 2 * (width / height)
        sensor = {"type": "orthographic", "to_world": frame.scale([-sx, sy, 1.0]),
                  "near_clip": near_clip, "far_clip": far_clip}
        fov = None
    else:
        fov = math.degrees(2 * math.atan(0.5 * plane_height / cam.focal_length))
        sensor = {"type": "perspective", "fov": fov, "fov_axis": "y", "near_clip": near_clip,
                  "far_clip": far_clip, "to_world": frame.scale([-1.0, 1.0, 1.0])}
        if cam.projection == "PERSPECTIVE_DOF" and cam.aperture > 0:
            sensor.update({"type": "thinlens", "focus_distance": cam.focal_length,
                           "aperture_radius": cam.aperture * plane_width / 2})
    sensor["film"] = film
    sensor["sampler"] = sampler
    return sensor, fov


def unsupported_note(path, message: str, lines: list) -> str:
    """The warning for a keyword that was read but cannot be expressed: the
    first line it is on, and up to five more."""
    more = ""
    if len(lines) > 1:
        shown = ", ".join(str(n) for n in lines[1:6])
        more = f" (also on line{'s' if len(lines) > 2 else ''} {shown}" + (
            f" and {len(lines) - 6} more)" if len(lines) > 6 else ")")
    return f"{path}:{lines[0]}: not supported, ignored: {message}{more}"


# --------------------------------------------------------------------------
# Building
# --------------------------------------------------------------------------

def _finite_bounds(parser: _Parser) -> tuple[np.ndarray, np.ndarray] | None:
    """Box around all finite geometry (planes and infinite cylinders left
    out), or None if there is none."""
    lows, highs = [], []

    def add(points, radius=0.0):
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(points):
            r = np.abs(np.asarray(radius, dtype=np.float64)).reshape(-1, 1)
            lows.append((points - r).min(axis=0))
            highs.append((points + r).max(axis=0))

    for bucket in parser.buckets.values():
        for (_, normals), flat in bucket.polygons.items():
            add(np.asarray(flat).reshape(-1, 6 if normals else 3)[:, :3])
        for flat in bucket.cones.values():
            data = np.asarray(flat).reshape(-1, 8)
            add(data[:, 0:3], data[:, 3])
            add(data[:, 4:7], data[:, 7])
        for flat in bucket.spheres.values():
            data = np.asarray(flat).reshape(-1, 4)
            add(data[:, :3], data[:, 3])
        if bucket.rings:
            data = np.asarray(bucket.rings).reshape(-1, 8)
            add(data[:, 0:3], data[:, 7])
        if bucket.boxes:
            add(np.asarray(bucket.boxes).reshape(-1, 3))
    if not lows:
        return None
    return np.min(lows, axis=0), np.max(highs, axis=0)


def _geometry(parser: _Parser, segments: int, half: float) -> tuple[list, dict[str, int]]:
    """Per material: ``(texture, (positions, faces, normals, uv) or None,
    Mitsuba spheres (k, 4), whether they carry Tachyon's sphere uv)``; and
    the degenerate primitives dropped per keyword."""
    dropped: dict[str, int] = {}

    def lost(kind: str, count: int) -> None:
        if count:
            dropped[kind] = dropped.get(kind, 0) + count

    materials = []
    for texture, bucket in parser.buckets.items():
        pieces = []
        for (kind, has_normals), flat in bucket.polygons.items():
            piece, n = nff.polygon_pieces(flat, 3, has_normals)
            lost(kind, n)
            pieces.append(piece)
        cones = dict(bucket.cones)
        if bucket.cylinders:
            data = np.asarray(bucket.cylinders).reshape(-1, 7)
            axis, length = nff._unit(data[:, 3:6])
            ok = length > 0
            lost("CYLINDER", int(np.count_nonzero(~ok)))
            data, axis = data[ok], axis[ok]
            r = data[:, 6:7]
            rows = np.concatenate([data[:, 0:3] - half * axis, r, data[:, 0:3] + half * axis, r], 1)
            cones["CYLINDER"] = rows.ravel().tolist()
        for kind, flat in cones.items():
            if flat:
                piece, n = nff.cone_piece(flat, segments)
                lost(kind, n)
                pieces.append(piece)
        if bucket.rings:
            piece, n = ring_piece(bucket.rings, 2 * segments)
            lost("RING", n)
            pieces.append(piece)
        if bucket.boxes:
            piece, n = box_piece(bucket.boxes)
            lost("BOX", n)
            pieces.append(piece)
        if bucket.planes:
            piece, n = plane_piece(bucket.planes, half)
            lost("PLANE", n)
            pieces.append(piece)
        spheres = []
        for kind, flat in bucket.spheres.items():
            rows, n = nff.sphere_rows(flat)
            lost(kind, n)
            spheres.append(rows)
        spheres = np.concatenate(spheres) if spheres else np.zeros((0, 4))
        # Mitsuba's sphere uv carries Tachyon's spherical map about the
        # sphere's own centre; other textured spheres become meshes.
        uv_spheres = False
        mapping = texture.mapping
        if len(spheres) and mapping != "constant":
            if mapping == "sphere":
                centred = np.all(np.isclose(spheres[:, :3], texture.center, rtol=1e-6,
                                            atol=1e-6 * np.abs(spheres[:, 3:4])), axis=1)
            else:
                centred = np.zeros(len(spheres), dtype=bool)
            if not centred.all():
                pieces.append(_sphere_piece(spheres[~centred], segments))
            spheres = spheres[centred]
            uv_spheres = True
        pieces = [p for p in pieces if p is not None and len(p.faces)]
        mesh = None
        if pieces:
            positions, faces, normals = nff._merge(pieces)
            uv = None
            if mapping != "constant":
                positions, faces, normals, uv = _texcoords(texture, positions, faces, normals)
            mesh = (positions, faces, normals, uv)
        materials.append((texture, mesh, spheres, uv_spheres))
    return materials, dropped


#: Sphere frame whose local z is world -y and whose local (x, y) are world
#: (x, z): Mitsuba's sphere uv (u = atan2(y, x) / 2pi, v = acos(z) / pi) is
#: then Tachyon's xyztospr (u = atan2(z, x) / 2pi, v = acos(-y) / pi).
_SPHERE_UV_FRAME = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                    [0.0, 0.0, 0.0, 1.0]]


def _scene_dict(parser: _Parser, materials: list, bounds, size: float,
                portable: bool, load) -> tuple[dict, dict]:
    cam = parser.camera
    width, height = parser.resolution
    centre = np.asarray(cam.center, dtype=np.float64)
    view = np.asarray(cam.view, dtype=np.float64)
    view = view / np.linalg.norm(view)
    if bounds is not None:
        reference = (bounds[0] + bounds[1]) / 2
    else:
        reference = centre + view
    # Far: past the farthest corner of everything, planes included.
    lows, highs = [centre], [centre]
    for _, mesh, spheres, _ in materials:
        if mesh is not None:
            lows.append(mesh[0].min(axis=0))
            highs.append(mesh[0].max(axis=0))
        if len(spheres):
            r = np.abs(spheres[:, 3:4])
            lows.append((spheres[:, :3] - r).min(axis=0))
            highs.append((spheres[:, :3] + r).max(axis=0))
    low, high = np.min(lows, axis=0), np.max(highs, axis=0)
    far = 2.0 * float(np.linalg.norm(np.maximum(np.abs(low - centre), np.abs(high - centre))))
    sensor, fov = camera_to_sensor(cam, width, height, *nff.clip_range(1e-4 * size, far))
    scene = {"type": "scene", "sensor": sensor}

    view_distance = float(np.linalg.norm(reference - centre)) or 1.0
    for i, light in enumerate(parser.lights):
        color = [float(c) for c in light.color]
        if light.kind == "DIRECTIONAL_LIGHT":
            scene[f"light_{i}"] = {"type": "directional", "direction": list(light.direction),
                                   "irradiance": {"type": "rgb",
                                                  "value": [math.pi * c for c in color]}}
            continue
        if not portable:
            scene[f"light_{i}"] = classic_light(light)
            continue
        distance = float(np.linalg.norm(np.asarray(light.center) - reference)) or view_distance
        intensity, exact = light_intensity(color, distance, light.attenuation)
        c, l, q = light.attenuation
        if light.attenuation_line and not exact and (l != 0 or q != 0):
            parser._note(f"ATTENUATION {light.attenuation_line}",
                         f"ATTENUATION {c:g} {l:g} {q:g} (a point light falls off as 1/d^2 "
                         f"only; matched at distance {distance:.4g})", light.attenuation_line)
        emitter = {"type": "point", "position": list(light.center),
                   "intensity": {"type": "rgb", "value": intensity}}
        if light.kind == "SPOTLIGHT":
            direction = np.asarray(light.direction, dtype=np.float64)
            _, helper, _ = _basis(direction[None])
            emitter = {"type": "spot",
                       "to_world": mi.ScalarTransform4f().look_at(
                           origin=list(light.center),
                           target=list(np.asarray(light.center) + direction),
                           up=list(helper[0])),
                       "intensity": emitter["intensity"],
                       "cutoff_angle": float(light.falloff[1]),
                       # Mitsuba divides by cutoff - beam width: keep them apart.
                       "beam_width": float(min(light.falloff[0],
                                               light.falloff[1] * (1 - 1e-4)))}
        scene[f"light_{i}"] = emitter

    stats = {"triangles": 0, "meshes": 0, "spheres": 0}
    for m, (texture, mesh, spheres, uv_spheres) in enumerate(materials):
        if mesh is None and len(spheres) == 0:
            continue
        factory = _texture_factory(texture, parser.images, portable)
        phong = (texture.phong, texture.phong_size, texture.phong_type)
        bsdf = load(material_to_bsdf(texture.color, texture.diffuse, texture.specular,
                                     texture.opacity, factory, phong, texture.ambient, portable))
        if mesh is not None:
            positions, faces, normals, texcoords = mesh
            scene[f"mesh_{m}"] = nff._make_mesh(f"mesh_{m}", positions, faces, normals, bsdf,
                                                texcoords)
            stats["triangles"] += len(mesh[1])
            stats["meshes"] += 1
        frame = mi.ScalarTransform4f(_SPHERE_UV_FRAME)
        for i, (x, y, z, r) in enumerate(spheres.tolist()):
            shape = {"type": "sphere", "bsdf": bsdf}
            if uv_spheres:
                shape["to_world"] = (mi.ScalarTransform4f().translate([x, y, z]) @ frame
                                     @ mi.ScalarTransform4f().scale(abs(r)))
            else:
                shape.update({"center": [x, y, z], "radius": abs(r)})
            scene[f"sphere_{m}_{i}"] = shape
            stats["spheres"] += 1
    stats["fov"] = fov
    stats["reference"] = tuple(float(x) for x in reference)
    return scene, stats


# --------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------

def read_tachyon(path: str | os.PathLike, **options) -> dict:
    """The Mitsuba scene dict of a Tachyon file (see
    :func:`read_tachyon_with_info`)."""
    return read_tachyon_with_info(path, **options)[0]


def read_tachyon_with_info(path: str | os.PathLike, *, segments: int = SEGMENTS,
                           portable: bool = False,
                           load=mi.load_dict) -> tuple[dict, TachyonInfo]:
    """``(scene_dict, info)`` for a Tachyon ``.dat`` file; materials are
    ``classic`` BSDFs, or Mitsuba's own plugins with ``portable=True``
    (:func:`material_to_bsdf`).
    ``load`` makes each BSDF and emitter from its dict (``mi.load_dict``;
    ``timebound convert`` passes one that remembers the dicts).

    Raises :class:`SceneFormatError` (file:line: what was expected) for a
    file that is not valid Tachyon input (a missing or unreadable image map
    included), and ``OSError`` if the scene file cannot be read. Warns
    (``UserWarning``): once per unsupported keyword (with its lines), once
    per file for the shading terms that were ignored (OUTLINE, TRANSMODE;
    AMBIENT and PHONG too with ``portable=True``),
    once per procedural texture that fell back to the colour, and once per
    file for degenerate primitives dropped.
    """
    path = os.fspath(path)
    with open(path, "rb") as f:
        text = f.read().decode("latin-1")
    parser = _Parser(path, text).parse()
    cam = parser.camera
    bounds = _finite_bounds(parser)
    points = [np.asarray(cam.center, dtype=np.float64)]
    if bounds is not None:
        points += [bounds[0], bounds[1]]
    size = float(np.linalg.norm(np.max(points, axis=0) - np.min(points, axis=0))) or 1.0
    materials, dropped = _geometry(parser, segments, PLANE_SCALE * size)
    scene, stats = _scene_dict(parser, materials, bounds, size, portable, load)

    for message, lines in parser.notes.values():
        warnings.warn(unsupported_note(path, message, lines), stacklevel=2)
    ignored = {name: lines for name, lines in parser.terms.items()
               if portable or name not in CLASSIC_TERMS}
    if ignored:
        detail = "; ".join(f"{name} ({len(lines)} texture{'s' if len(lines) > 1 else ''}, first "
                           f"on line {lines[0]})" for name, lines in ignored.items())
        bsdfs = "Mitsuba's standard BSDFs" if portable else "the classic BSDF"
        warnings.warn(f"{path}:{min(l[0] for l in ignored.values())}: {bsdfs} cannot express "
                      f"these Tachyon shading terms, ignored: {detail}", stacklevel=2)
    total_dropped = sum(dropped.values())
    if total_dropped:
        detail = ", ".join(f"{v} {k}" for k, v in dropped.items())
        warnings.warn(f"{path}: dropped {total_dropped} degenerate primitive(s) ({detail})",
                      stacklevel=2)
    unsupported = {message: list(lines) for message, lines in parser.notes.values()}
    info = TachyonInfo(
        path=path, background=tuple(float(c) for c in parser.background),
        max_depth=cam.raydepth + 1, raydepth=cam.raydepth, antialiasing=cam.antialiasing,
        resolution=parser.resolution,
        projection=scene["sensor"]["type"], fov=stats["fov"], counts=dict(parser.counts),
        dropped=total_dropped, dropped_by_kind=dropped, triangles=stats["triangles"],
        meshes=stats["meshes"], spheres=stats["spheres"], lights=len(parser.lights),
        ignored=tuple(ignored), unsupported=unsupported,
        reference_point=stats["reference"])
    return scene, info
