"""The Tachyon reader: the example scenes convert, load and render; the
camera, every primitive, TEXALIAS and image maps are built right; bad input
is reported with file and line."""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import timebound  # noqa: F401  (sets the variant)
import mitsuba as mi

from timebound.scenes import SceneFormatError, read_tachyon, read_tachyon_with_info, to_dict
from timebound.scenes import tachyon
from conftest import mesh_arrays, meshes

TACHYON = Path(__file__).resolve().parents[2] / "shared" / "scenes" / "tachyon"
DAT_FILES = sorted(TACHYON.glob("*.dat")) if TACHYON.is_dir() else []
needs_tachyon = pytest.mark.skipif(not DAT_FILES, reason=f"Tachyon scenes not found in {TACHYON}")

# Twelve lines; a body written after it starts on line 13.
HEADER = """BEGIN_SCENE
RESOLUTION 32 32
CAMERA
  ZOOM 1.0
  ASPECTRATIO 1.0
  ANTIALIASING 0
  RAYDEPTH 3
  CENTER 0 0 -10
  VIEWDIR 0 0 1
  UPDIR 0 1 0
END_CAMERA
LIGHT CENTER 0 0 -10 RAD 0.1 COLOR 1 1 1
"""
WHITE = "TEXTURE AMBIENT 0 DIFFUSE 1 SPECULAR 0 OPACITY 1 COLOR 1 1 1 TEXFUNC 0"


def write(tmp_path, body: str, header: str = HEADER, name: str = "scene.dat",
          end: str = "END_SCENE\n") -> Path:
    path = tmp_path / name
    path.write_text(header + body + end)
    return path


def quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_tachyon_with_info(path, **kw)




def area(arrays) -> float:
    p = arrays["positions"][arrays["faces"]]
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def render(scene_dict: dict, size: int, spp: int, max_depth: int, integrator: str = "path"):
    scene_dict["sensor"]["film"]["width"] = scene_dict["sensor"]["film"]["height"] = size
    scene_dict["sensor"]["sampler"]["sample_count"] = spp
    scene_dict["integrator"] = {"type": integrator, "max_depth": max_depth}
    scene = mi.load_dict(scene_dict)
    return np.array(mi.render(scene, seed=1))


# --------------------------------------------------------------------------
# The example scenes
# --------------------------------------------------------------------------

def _first_words(path: Path) -> dict[str, int]:
    """Count tokens that start a statement, independently of the reader
    (upper-cased first words of lines; the example files put one object
    keyword first on its line)."""
    counts: dict[str, int] = {}
    for line in path.read_text(encoding="latin-1").split("\n"):
        words = line.split("#", 1)[0].split()
        if words:
            counts[words[0].upper()] = counts.get(words[0].upper(), 0) + 1
    return counts


@needs_tachyon
@pytest.mark.parametrize("path", DAT_FILES, ids=[p.name for p in DAT_FILES])
def test_example_file_converts_and_loads(path):
    scene_dict, info = quiet(path)
    scene = mi.load_dict(scene_dict)
    words = _first_words(path)
    for key in ("SPHERE", "TRI", "STRI", "PLANE", "RING", "FCYLINDER", "LIGHT", "TEXDEF"):
        assert info.counts.get(key, 0) == words.get(key, 0), key
    assert info.dropped == 0
    assert len(scene.shapes()) == info.meshes + info.spheres
    assert len(scene.emitters()) == info.lights == words.get("LIGHT", 0)
    text = path.read_text(encoding="latin-1")
    width, height = (int(v) for v in re.search(r"(?i)resolution\s+(\d+)\s+(\d+)", text).groups())
    assert list(scene.sensors()[0].film().size()) == [width, height]
    raydepth = int(re.search(r"(?i)raydepth\s+(\d+)", text).group(1))
    assert info.raydepth == raydepth and info.max_depth == raydepth + 1
    background = re.search(r"(?i)^\s*background\s+(\S+)\s+(\S+)\s+(\S+)", text, re.M)
    expected = tuple(float(v) for v in background.groups()) if background else (0.0, 0.0, 0.0)
    assert info.background == expected
    bbox = scene.bbox()
    assert np.all(np.isfinite(np.array(bbox.min))) and np.all(np.isfinite(np.array(bbox.max)))


@needs_tachyon
@pytest.mark.parametrize("name", ["2balls.dat", "transtest.dat"])
def test_example_tiny_render_is_finite_and_lit(name):
    scene_dict, info = quiet(TACHYON / name)
    image = render(scene_dict, size=32, spp=2, max_depth=info.max_depth)
    assert image.shape == (32, 32, 3)
    assert np.all(np.isfinite(image))
    assert image.mean() > 0.01          # lit, not black


@needs_tachyon
def test_example_warnings_name_what_was_ignored():
    # The classic BSDF has AMBIENT, PHONG and Tachyon's wood; Mitsuba's own
    # plugins have none of them.
    from timebound.scenes.mitsuba_xml import Recorder
    recorder = Recorder()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_tachyon(TACHYON / "sc98.dat", load=recorder)
    woods = [w for _, d in recorder.sources.values() for w in _find(d, "tachyon_wood")]
    # The diffuse term (Kd 0.6) and the ambient one (Ka 0.1) take its colour.
    assert sorted(w["weight"] for w in woods) == [pytest.approx(0.1), pytest.approx(0.6)]
    assert all(w["center"] == [10.0, -200.0, 110.3] and w["scale"] == [0.01] * 3
               for w in woods)
    with pytest.warns(UserWarning) as record:
        read_tachyon(TACHYON / "sc98.dat", portable=True)
    ignored = [str(w.message) for w in record if "shading terms" in str(w.message)]
    assert len(ignored) == 1 and "AMBIENT" in ignored[0] and "PHONG" in ignored[0]
    assert "TEXFUNC 4 (wood) (1 texture, first on line 36)" in ignored[0]


# --------------------------------------------------------------------------
# Camera
# --------------------------------------------------------------------------

def _one_sphere(tmp_path, x: float, y: float = 0.0, camera: str = "", name="s.dat"):
    header = HEADER.replace("END_CAMERA\n", camera + "END_CAMERA\n")
    body = f"SPHERE CENTER {x} {y} 0 RAD 1 {WHITE}\n"
    return read_tachyon_with_info(write(tmp_path, body, header=header, name=name))


def _centroid(image) -> tuple[float, float]:
    lum = image.sum(axis=2)
    rows, cols = np.indices(lum.shape)
    return float((cols * lum).sum() / lum.sum()), float((rows * lum).sum() / lum.sum())


def test_camera_left_right_up_down(tmp_path):
    """Camera at z = -10 looking down +z with +y up: Tachyon's right is
    UPDIR x VIEWDIR = +x, so a sphere at x < 0 is in the left half."""
    left, info = _one_sphere(tmp_path, -2.5, name="left.dat")
    img = render(left, 32, 4, info.max_depth)
    assert img[:, :16].sum() > 20 * img[:, 16:].sum()
    right, _ = _one_sphere(tmp_path, 2.5, name="right.dat")
    img = render(right, 32, 4, info.max_depth)
    assert img[:, 16:].sum() > 20 * img[:, :16].sum()
    up, _ = _one_sphere(tmp_path, 0.0, 2.5, name="up.dat")
    img = render(up, 32, 4, info.max_depth)
    assert img[:16].sum() > 20 * img[16:].sum()


def test_zoom_convention(tmp_path):
    """ZOOM 1: the image plane at distance 1 is 1 high (and wide): a
    sphere at x/z = 0.25 lands at 3/4 of the width; ZOOM 2 at the edge."""
    scene_dict, info = _one_sphere(tmp_path, 2.5, name="z1.dat")
    assert info.fov == pytest.approx(math.degrees(2 * math.atan(0.5)))
    assert scene_dict["sensor"]["fov"] == pytest.approx(53.130102)
    x, y = _centroid(render(scene_dict, 32, 4, info.max_depth))
    assert x == pytest.approx(0.75 * 32, abs=0.8) and y == pytest.approx(16, abs=0.8)
    header = HEADER.replace("ZOOM 1.0", "ZOOM 2.0")
    scene_dict, info = read_tachyon_with_info(
        write(tmp_path, f"SPHERE CENTER 1.25 0 0 RAD 0.5 {WHITE}\n", header=header, name="z2.dat"))
    assert info.fov == pytest.approx(math.degrees(2 * math.atan(0.25)))
    x, _ = _centroid(render(scene_dict, 32, 4, info.max_depth))
    assert x == pytest.approx(0.75 * 32, abs=0.8)


def test_orthographic_and_depth_of_field(tmp_path):
    header = HEADER.replace("\nCAMERA\n", "\nCAMERA\n  PROJECTION ORTHOGRAPHIC\n")
    scene_dict, info = read_tachyon_with_info(
        write(tmp_path, f"SPHERE CENTER -0.25 0 0 RAD 0.1 {WHITE}\n", header=header, name="o.dat"))
    assert info.projection == "orthographic" and info.fov is None
    x, _ = _centroid(render(scene_dict, 32, 4, info.max_depth))
    assert x == pytest.approx(0.25 * 32, abs=0.8)      # the 1 x 1 plane of the eye
    header = HEADER.replace("\nCAMERA\n", "\nCAMERA\n  PROJECTION PERSPECTIVE_DOF\n"
                                        "  FOCALLENGTH 10\n  APERTURE 0.05\n")
    scene_dict, info = read_tachyon_with_info(
        write(tmp_path, f"SPHERE CENTER 0 0 0 RAD 1 {WHITE}\n", header=header, name="d.dat"))
    sensor = scene_dict["sensor"]
    assert sensor["type"] == "thinlens" and sensor["focus_distance"] == 10
    assert sensor["aperture_radius"] == pytest.approx(0.05 * 1.0 / 2)
    assert info.fov == pytest.approx(math.degrees(2 * math.atan(0.05)))
    mi.load_dict(scene_dict)


# --------------------------------------------------------------------------
# Primitives
# --------------------------------------------------------------------------

def test_each_primitive(tmp_path):
    body = "\n".join([
        "TEXDEF w " + WHITE.replace("TEXTURE ", ""),
        "SPHERE CENTER 0 0 5 RAD 1 w",
        "PLANE CENTER 0 -3 0 NORMAL 0 1 0 w",
        "RING CENTER 0 0 0 NORMAL 0 0 1 INNER 1 OUTER 2 w",
        "CYLINDER CENTER 5 0 0 AXIS 0 1 0 RAD 0.5 w",
        "FCYLINDER BASE -5 0 0 APEX -5 2 0 RAD 0.5 w",
        "POLYCYLINDER POINTS 3 0 0 0 1 0 0 1 1 0 RAD 0.1 w",
        "BOX MIN 1 1 1 MAX 2 3 4 w",
        "TRI V0 0 0 0 V1 1 0 0 V2 0 1 0 w",
        "STRI V0 0 0 0 V1 1 0 0 V2 0 1 0 N0 0 0 1 N1 0 0 1 N2 0.6 0 0.8 w",
        "VCSTRI V0 0 0 9 V1 1 0 9 V2 0 1 9 N0 0 0 1 N1 0 0 1 N2 0 0 1 "
        "C0 1 0 0 C1 0 1 0 C2 0 0 1 w",
        "VERTEXARRAY NUMVERTS 4 COORDS 0 0 0 1 0 0 1 1 0 0 1 0 w",
        "  TRIMESH 2 0 1 2 0 2 3 TRISTRIP 4 0 1 3 2 END_VERTEXARRAY", ""])
    scene_dict, info = quiet(write(tmp_path, body))
    scene = mi.load_dict(scene_dict)
    for key in ("SPHERE", "PLANE", "RING", "CYLINDER", "FCYLINDER", "POLYCYLINDER", "BOX", "TRI",
                "STRI", "VCSTRI", "VERTEXARRAY"):
        assert info.counts[key] == 1, key
    assert any("VCSTRI" in message for message in info.unsupported)
    assert info.meshes == 1                      # one material: all triangles in one mesh
    assert info.spheres == 1 + 3                 # the sphere and the polycylinder's joints
    assert len(scene.shapes()) == 1 + 4
    (mesh,) = meshes(scene_dict)
    a = mesh_arrays(mesh)
    assert "normals" in a                        # STRI and the cylinders are smooth
    pos = a["positions"]
    # The box's corners, the ring's radii, the long "infinite" cylinder.
    assert np.any(np.all(np.isclose(pos, [2, 3, 4]), axis=1))
    near_ring = np.abs(pos[:, 2]) < 1e-6
    r = np.linalg.norm(pos[near_ring][:, :2], axis=1)
    segments = 2 * tachyon.SEGMENTS
    assert np.isclose(r, 2.0, atol=1e-5).sum() >= segments
    assert np.isclose(r, 1.0, atol=1e-5).sum() >= segments
    cyl = np.isclose(np.hypot(pos[:, 0] - 5, pos[:, 2]), 0.5, atol=1e-4)
    assert cyl.any() and pos[cyl, 1].max() > 100 and pos[cyl, 1].min() < -100
    fcyl = np.isclose(np.hypot(pos[:, 0] + 5, pos[:, 2]), 0.5, atol=1e-4)
    assert fcyl.any() and pos[fcyl, 1].max() == pytest.approx(2)
    assert pos[fcyl, 1].min() == pytest.approx(0)
    plane = np.isclose(pos[:, 1], -3)
    assert plane.sum() >= 4 and np.ptp(pos[plane, 0]) > 1000
    # STRI keeps its (normalised) normal; TRISTRIP and TRIMESH add 2 each.
    assert np.any(np.all(np.isclose(a["normals"], [0.6, 0, 0.8], atol=1e-6), axis=1))
    tri_counts = {"BOX": 12, "TRI": 1, "STRI": 1, "VCSTRI": 1, "VERTEXARRAY": 4}
    assert len(a["faces"]) > sum(tri_counts.values())
    assert info.triangles == len(a["faces"])


def test_degenerate_geometry_is_dropped_and_counted(tmp_path):
    body = "\n".join([
        f"SPHERE CENTER 0 0 0 RAD 0 {WHITE}",
        f"TRI V0 0 0 0 V1 1 1 1 V2 2 2 2 {WHITE}",
        f"RING CENTER 0 0 0 NORMAL 0 0 1 INNER 2 OUTER 1 {WHITE}",
        f"FCYLINDER BASE 0 0 0 APEX 0 0 0 RAD 1 {WHITE}",
        f"BOX MIN 0 0 0 MAX 1 0 1 {WHITE}",
        f"TRI V0 0 0 0 V1 1 0 0 V2 0 1 0 {WHITE}", ""])
    with pytest.warns(UserWarning, match=r"dropped 5 degenerate"):
        scene_dict, info = read_tachyon_with_info(write(tmp_path, body))
    assert info.dropped == 5
    assert info.dropped_by_kind == {"SPHERE": 1, "TRI": 1, "RING": 1, "FCYLINDER": 1, "BOX": 1}
    assert info.triangles == 1 and info.spheres == 0
    mi.load_dict(scene_dict)


def test_texalias_shares_the_material(tmp_path):
    body = ("TEXDEF red AMBIENT 0 DIFFUSE 0.8 SPECULAR 0 OPACITY 1 COLOR 1 0 0 TEXFUNC 0\n"
            "TEXALIAS crimson red\n"
            "TRI V0 0 0 0 V1 1 0 0 V2 0 1 0 red\n"
            "TRI V0 0 0 1 V1 1 0 1 V2 0 1 1 crimson\n"
            f"TRI V0 0 0 2 V1 1 0 2 V2 0 1 2 {WHITE}\n")
    scene_dict, info = read_tachyon_with_info(write(tmp_path, body))
    assert info.counts["TEXALIAS"] == 1
    assert info.meshes == 2
    faces = sorted(len(mesh_arrays(m)["faces"]) for m in meshes(scene_dict))
    assert faces == [1, 2]
    with pytest.warns(UserWarning, match=r"scene.dat:13: .*undefined texture 'nothing'"):
        read_tachyon(write(tmp_path, "TEXALIAS a nothing\n"))


# --------------------------------------------------------------------------
# Image maps
# --------------------------------------------------------------------------

def _ppm(path: Path, pixels: np.ndarray, ascii: bool = False) -> None:
    h, w, _ = pixels.shape
    if ascii:
        path.write_text(f"P3\n# made by a test\n{w} {h}\n255\n"
                        + " ".join(str(int(v)) for v in pixels.ravel()) + "\n")
    else:
        path.write_bytes(f"P6\n# made by a test\n{w} {h}\n255\n".encode()
                         + pixels.astype(np.uint8).tobytes())


def test_read_ppm_binary_and_ascii(tmp_path):
    pixels = np.arange(2 * 3 * 3).reshape(2, 3, 3) * 10
    _ppm(tmp_path / "a.ppm", pixels)
    _ppm(tmp_path / "b.ppm", pixels, ascii=True)
    for name in ("a.ppm", "b.ppm"):
        image = tachyon.read_ppm(tmp_path / name)
        assert image.shape == (2, 3, 3) and image.dtype == np.float32
        np.testing.assert_allclose(image, pixels / 255.0, atol=1e-7)


def test_planar_image_map_orientation(tmp_path):
    """A plane facing an orthographic camera with an 8 x 1 image (red |
    blue) mapped once across the view: red on the left, blue on the right."""
    (tmp_path / "maps").mkdir()
    pixels = np.zeros((1, 8, 3))
    pixels[0, :4] = [255, 0, 0]
    pixels[0, 4:] = [0, 0, 255]
    _ppm(tmp_path / "maps" / "rb.ppm", pixels)
    header = HEADER.replace("\nCAMERA\n", "\nCAMERA\n  PROJECTION ORTHOGRAPHIC\n").replace(
        "LIGHT CENTER 0 0 -10 RAD 0.1 COLOR 1 1 1", "DIRECTIONAL_LIGHT DIRECTION 0 0 1 COLOR 1 1 1")
    body = ("PLANE CENTER 0 0 0 NORMAL 0 0 -1 TEXTURE AMBIENT 0 DIFFUSE 1 SPECULAR 0 OPACITY 1\n"
            "  COLOR 1 1 1 TEXFUNC 9 maps/rb.ppm CENTER -0.5 0 0 ROTATE 0 0 0 SCALE 1 1 1\n"
            "  UAXIS 1 0 0 VAXIS 0 1 0\n")
    scene_dict, info = read_tachyon_with_info(write(tmp_path, body, header=header))
    (mesh,) = meshes(scene_dict)
    assert mesh.has_vertex_texcoords()
    img = render(scene_dict, 16, 4, 2)
    left, right = img[:, 2:6].mean(axis=(0, 1)), img[:, 10:14].mean(axis=(0, 1))
    assert left[0] > 0.5 and left[2] < 0.1, left
    assert right[2] > 0.5 and right[0] < 0.1, right
    assert np.allclose(left[0], 1.0, atol=0.05)          # irradiance pi * colour: 1 back


def test_spherical_image_map_uses_the_sphere_uv(tmp_path):
    """Tachyon's spherical map has its pole on y and v = acos(-y/r)/pi:
    the first row of the file (v = 0) belongs to the -y pole. An image
    whose first row is red and second blue: red below, blue above."""
    pixels = np.zeros((2, 1, 3))
    pixels[0] = [255, 0, 0]
    pixels[1] = [0, 0, 255]
    _ppm(tmp_path / "tb.ppm", pixels, ascii=True)
    body = ("SPHERE CENTER 0 0 0 RAD 3 TEXTURE AMBIENT 0 DIFFUSE 1 SPECULAR 0 OPACITY 1\n"
            "  COLOR 1 1 1 TEXFUNC 7 tb.ppm CENTER 0 0 0 ROTATE 0 0 0 SCALE 1 1 1\n")
    scene_dict, info = read_tachyon_with_info(write(tmp_path, body))
    assert info.spheres == 1 and info.meshes == 0
    assert "to_world" in scene_dict["sphere_0_0"]
    img = render(scene_dict, 16, 4, 2)
    top, bottom = img[3:6, 6:10].mean(axis=(0, 1)), img[10:13, 6:10].mean(axis=(0, 1))
    assert bottom[0] > 2 * bottom[2] and top[2] > 2 * top[0], (top, bottom)


def test_checker_is_tachyons_3d_checker_on_a_plane(tmp_path):
    """TEXFUNC 1 on the plane y = 0 seen from above: each pixel's albedo
    is Tachyon's checker_texture at that point (cells 1/3 wide, centred on
    CENTER; orange where the cell indices sum to an odd number)."""
    header = HEADER.replace("\nCAMERA\n", "\nCAMERA\n  PROJECTION ORTHOGRAPHIC\n").replace(
        "CENTER 0 0 -10\n  VIEWDIR 0 0 1\n  UPDIR 0 1 0", "CENTER 0.05 5 0\n  VIEWDIR 0 -1 0\n"
        "  UPDIR 0 0 1")
    body = ("PLANE CENTER 0 0 0 NORMAL 0 1 0 TEXTURE AMBIENT 0 DIFFUSE 1 SPECULAR 0 OPACITY 1\n"
            "  COLOR 1 1 1 TEXFUNC 1 CENTER 0.05 0 0 ROTATE 0 0 0 SCALE 1 1 1\n")
    scene_dict, info = read_tachyon_with_info(write(tmp_path, body, header=header))
    scene_dict["sensor"]["sampler"]["sample_count"] = 4
    scene_dict["integrator"] = {"type": "aov", "aovs": "a:albedo"}
    albedo = np.array(mi.render(mi.load_dict(scene_dict), seed=1))[..., -3:]
    centres = (np.arange(32) + 0.5) / 32
    # Pixel centres relative to the texture centre (camera and texture are
    # both shifted by 0.05 in x, off the symmetric cell layout).
    x = np.broadcast_to((centres - 0.5)[None, :], (32, 32))
    z = np.broadcast_to((0.5 - centres)[:, None], (32, 32))
    cells = np.floor(3 * np.abs(x) + 0.5) + np.floor(0.5) + np.floor(3 * np.abs(z) + 0.5)
    odd = (cells % 2) == 1
    expected = np.where(odd[..., None], tachyon.CHECKER_ODD, tachyon.CHECKER_EVEN)

    def near_border(t):                     # within half a pixel (1/64) of a cell border
        f = (3 * np.abs(t) + 0.5) % 1
        return np.minimum(f, 1 - f) < 3 / 64 * 1.05

    inside = ~(near_border(x) | near_border(z))
    assert inside.sum() > 400 and odd[inside].any() and (~odd[inside]).any()
    np.testing.assert_allclose(albedo[inside], expected[inside], atol=1e-3)


# --------------------------------------------------------------------------
# Materials and lights
# --------------------------------------------------------------------------

def _find(d: dict, kind: str) -> list[dict]:
    out = [d] if d.get("type") == kind else []
    for v in d.values():
        if isinstance(v, dict):
            out += _find(v, kind)
    return out


def test_classic_material_has_every_term_of_tachyons_shader():
    # transtest's right sphere, Kd 0.5, opacity 0.3 -> T 0.7, with a Phong
    # highlight 0.4 of exponent 20: W = 0.5 + 0.7 + 2 * 0.4 / 21 > 1 divides
    # every weight (the ambient term is no reflection: kept).
    w = 1.2 + 0.8 / 21
    glass = tachyon.material_to_bsdf((1, 0.5, 0.5), 0.5, 0.0, 0.3, phong=(0.4, 20, "PLASTIC"),
                                     ambient=0.1)
    assert glass == {"type": "classic",
                     "diffuse_reflectance": {"type": "rgb", "value": pytest.approx(
                         [0.5 / w, 0.25 / w, 0.25 / w])},
                     "specular_transmittance": pytest.approx(0.7 / w),
                     "highlight_reflectance": pytest.approx(0.4 / w), "exponent": 20.0,
                     "ambient": {"type": "rgb", "value": pytest.approx([0.1, 0.05, 0.05])}}
    # A METAL highlight takes the colour; a textured one the texture.
    metal = tachyon.material_to_bsdf((1, 0.5, 0), 0.4, 0.5, 1.0, phong=(0.4, 20, "METAL"))
    assert metal["highlight_reflectance"]["value"] == pytest.approx([0.4, 0.2, 0.0])
    assert metal["specular_reflectance"] == 0.5 and "specular_transmittance" not in metal

    def checker(scale):
        return {"type": "checkerboard", "color0": scale, "color1": 0.0}

    textured = tachyon.material_to_bsdf((1, 1, 1), 0.8, 0.0, 1.0, checker,
                                        phong=(0.5, 9, "METAL"), ambient=0.2)
    assert textured["diffuse_reflectance"] == checker(0.8)   # W = 0.9: as given
    assert textured["highlight_reflectance"] == checker(0.5)
    assert textured["ambient"] == checker(0.2)
    for d in (glass, metal, textured):
        mi.load_dict(d)


def test_portable_material_weights_are_normalised():
    opaque = tachyon.portable_bsdf((0.5, 0.5, 0.5), 0.9, 0.0, 1.0)
    assert opaque["type"] == "twosided"
    assert opaque["bsdf"]["reflectance"]["value"] == pytest.approx([0.45] * 3)
    # transtest's right sphere: Kd 0.5, opacity 0.3 -> T 0.7, W = 1.2.
    glass = tachyon.portable_bsdf((1, 1, 1), 0.5, 0.0, 0.3)
    assert glass["type"] == "blendbsdf" and glass["bsdf_1"]["type"] == "null"
    assert glass["weight"] == pytest.approx(0.7 / 1.2)
    assert _find(glass, "diffuse")[0]["reflectance"]["value"] == pytest.approx([1.0] * 3)
    # W < 1: every term weighs exactly its own value.
    thin = tachyon.portable_bsdf((1, 1, 1), 0.2, 0.1, 0.6)
    assert thin["weight"] == pytest.approx(0.4)
    inner = thin["bsdf_0"]["bsdf"]
    assert inner["weight"] == pytest.approx(0.1 / 0.3)
    diffuse = _find(thin, "diffuse")[0]["reflectance"]["value"][0]
    mirror = _find(thin, "conductor")[0]["specular_reflectance"]["value"][0]
    assert (1 - 0.4) * (1 - inner["weight"]) * diffuse == pytest.approx(0.2)
    assert (1 - 0.4) * inner["weight"] * mirror == pytest.approx(0.1)
    assert tachyon.portable_bsdf((1, 1, 1), 0.0, 0.0, 0.0) == {"type": "null"}
    for d in (opaque, glass, thin):
        mi.load_dict(d)


def test_light_intensity_and_attenuation(tmp_path):
    body = ("LIGHT CENTER 0 10 0 RAD 0 ATTENUATION CONSTANT 0 LINEAR 0 QUADRATIC 0.5 "
            "COLOR 1 1 1\n"
            "LIGHT CENTER 0 0 10 RAD 0 ATTENUATION CONSTANT 1 LINEAR 0.2 QUADRATIC 0 "
            "COLOR 1 1 1\n"
            "SPOTLIGHT CENTER 0 0 -5 RAD 0 DIRECTION 0 0 1 FALLOFF_START 10 FALLOFF_END 20 "
            "COLOR 0.5 0.5 0.5\n"
            "BACKGROUND 0.1 0.2 0.3\n"
            f"SPHERE CENTER 0 0 0 RAD 1 {WHITE}\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # the classic light has every ATTENUATION
        scene_dict, info = read_tachyon_with_info(write(tmp_path, body))
    lights = [scene_dict[f"light_{i}"] for i in range(4)]
    assert all(light["type"] == "classic_light" for light in lights)
    assert [(light["constant"], light["linear"], light["quadratic"]) for light in lights] == [
        (1.0, 0.0, 0.0), (0.0, 0.0, 0.5), (1.0, 0.2, 0.0), (1.0, 0.0, 0.0)]
    assert lights[0]["irradiance"]["value"] == pytest.approx([math.pi] * 3)
    assert lights[3]["direction"] == [0, 0, 1] and lights[3]["cutoff_angle"] == 20
    assert lights[3]["beam_width"] == 10
    assert lights[3]["irradiance"]["value"] == pytest.approx([0.5 * math.pi] * 3)
    assert len(mi.load_dict(scene_dict).emitters()) == 4

    # Portable: Mitsuba's point and spot lights, matched at the reference point.
    with pytest.warns(UserWarning, match=r"scene.dat:14: not supported, ignored: ATTENUATION"):
        scene_dict, info = read_tachyon_with_info(write(tmp_path, body), portable=True)
    assert info.reference_point == (0.0, 0.0, 0.0)
    assert info.background == (0.1, 0.2, 0.3) and info.lights == 4
    # The header's light: no attenuation, 10 from the reference point.
    assert scene_dict["light_0"]["intensity"]["value"] == pytest.approx([math.pi * 100] * 3)
    assert scene_dict["light_1"]["intensity"]["value"] == pytest.approx([math.pi / 0.5] * 3)
    assert scene_dict["light_2"]["intensity"]["value"] == pytest.approx([math.pi * 100 / 3] * 3)
    spot = scene_dict["light_3"]
    assert spot["type"] == "spot" and spot["cutoff_angle"] == 20 and spot["beam_width"] == 10
    assert spot["intensity"]["value"] == pytest.approx([0.5 * math.pi * 25] * 3)
    scene = mi.load_dict(scene_dict)
    assert len(scene.emitters()) == 4


def test_unsupported_keywords_warn_with_their_line(tmp_path):
    body = ("FOG LINEAR START 0 END 10 DENSITY 1 COLOR 1 1 1\n"
            "TEXDEF p AMBIENT 0.3 DIFFUSE 0.5 SPECULAR 0 OPACITY 1 PHONG METAL 0.5 "
            "PHONG_SIZE 10 OUTLINE 0.5 OUTLINE_WIDTH 0.1 COLOR 1 1 1 "
            "TEXFUNC 3 CENTER 0 0 0 ROTATE 0 0 0 SCALE 1 1 1\n"
            "SPHERE CENTER 0 0 0 RAD 1 p\n")
    with pytest.warns(UserWarning) as record:
        read_tachyon(write(tmp_path, body))
    messages = [str(w.message) for w in record]
    assert any(m.startswith(f"{tmp_path / 'scene.dat'}:13:") and "FOG" in m for m in messages)
    assert any(":14:" in m and "TEXFUNC 3" in m and "marble" in m for m in messages)
    terms = [m for m in messages if "shading terms" in m]
    assert len(terms) == 1 and "OUTLINE" in terms[0] and "PHONG" not in terms[0]


# --------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------

BAD = {
    "missing number": ("SPHERE CENTER 0 0\n  RAD 1 w\n", 13, "3 numbers after 'CENTER'"),
    "nan": ("SPHERE CENTER 0 nan 0 RAD 1 w\n", 13, "finite"),
    "inf": ("TRI V0 0 0 0 V1 1 0 0\n V2 0 inf 0 w\n", 14, "finite"),
    # The numbers ran out at the end of line 13 (the next keyword is on 14).
    "keyword for a number": ("SPHERE CENTER 0 0 0 RAD\n COLOR w\n", 13, "after 'RAD'"),
    "unknown object": ("SPHERES CENTER 0 0 0 RAD 1 w\n", 13, "got 'SPHERES'"),
    "misspelt field": ("SPHERE CENTER 0 0 0\n RADIUS 1 w\n", 14, "expected 'RAD'"),
    "keyword for a texture": ("SPHERE CENTER 0 0 0 RAD 1\nSPHERE CENTER 1 1 1 RAD 1 w\n", 14,
                              "expected a texture"),
    "missing image": ("TEXDEF i AMBIENT 0 DIFFUSE 1 SPECULAR 0 OPACITY 1 COLOR 1 1 1\n"
                      " TEXFUNC 7 nowhere.ppm CENTER 0 0 0 ROTATE 0 0 0 SCALE 1 1 1\n", 14,
                      "nowhere.ppm"),
    "bad vertex index": ("VERTEXARRAY NUMVERTS 3 COORDS 0 0 0 1 0 0 0 1 0 w\n"
                         " TRIMESH 1\n 0 1 3\n END_VERTEXARRAY\n", 15, "vertex indices 0..2"),
    "bad phong": ("TEXDEF q AMBIENT 0 DIFFUSE 1 SPECULAR 0 OPACITY 1\n PHONG SHINY 0.5 "
                  "PHONG_SIZE 3 COLOR 1 1 1 TEXFUNC 0\n", 14, "PLASTIC or METAL"),
}
W_DEF = "TEXDEF w AMBIENT 0 DIFFUSE 1 SPECULAR 0 OPACITY 1 COLOR 1 1 1 TEXFUNC 0\n"


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_names_file_and_line(tmp_path, case):
    body, line, phrase = BAD[case]
    # Twelve lines again (the light makes way for the texture 'w'): the
    # body starts on line 13.
    header = HEADER.replace("LIGHT CENTER 0 0 -10 RAD 0.1 COLOR 1 1 1\n", W_DEF)
    path = write(tmp_path, body, header=header)
    with pytest.raises(SceneFormatError) as err:
        read_tachyon(path)
    assert str(err.value).startswith(f"{path}:{line}: "), str(err.value)
    assert phrase in str(err.value), str(err.value)
    assert err.value.line == line


def test_truncated_and_frameless_files(tmp_path):
    path = write(tmp_path, f"SPHERE CENTER 0 0 0 RAD 1 {WHITE}\n", end="")
    with pytest.raises(SceneFormatError, match=r":13: expected 'END_SCENE'"):
        read_tachyon(path)
    path = write(tmp_path, "SPHERE CENTER 0 0", end="", name="cut.dat")
    with pytest.raises(SceneFormatError, match=r"cut.dat:13: expected 3 numbers .* end of"):
        read_tachyon(path)
    path = write(tmp_path, "", header=HEADER.replace("BEGIN_SCENE\n", ""), name="nobegin.dat")
    with pytest.raises(SceneFormatError, match=r"nobegin.dat:1: expected 'BEGIN_SCENE'"):
        read_tachyon(path)
    camera = HEADER[HEADER.index("CAMERA"):HEADER.index("LIGHT")]
    path = write(tmp_path, "", header=HEADER.replace(camera, ""), name="nocam.dat")
    with pytest.raises(SceneFormatError, match=r"nocam.dat:\d+: expected a CAMERA block"):
        read_tachyon(path)
    cut = tmp_path / "cut.ppm"
    cut.write_bytes(b"P6\n4 4\n255\n" + bytes(10))
    body = ("TEXDEF i AMBIENT 0 DIFFUSE 1 SPECULAR 0 OPACITY 1 COLOR 1 1 1\n"
            " TEXFUNC 7 cut.ppm CENTER 0 0 0 ROTATE 0 0 0 SCALE 1 1 1\n")
    with pytest.raises(SceneFormatError, match=r"scene.dat:14: .*truncated pixel data"):
        read_tachyon(write(tmp_path, body))


def test_to_dict_picks_the_tachyon_reader(tmp_path):
    path = write(tmp_path, f"SPHERE CENTER 0 0 0 RAD 1 {WHITE}\n", name="Scene.DAT")
    scene_dict = to_dict(path)
    assert scene_dict["sensor"]["type"] == "perspective"
    assert scene_dict["sphere_0_0"]["radius"] == 1.0
