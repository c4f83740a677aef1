"""The NFF reader: SPD files convert and load, geometry is built right, bad
input is reported with file and line, degenerate primitives are dropped."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import drjit as dr
import numpy as np
import pytest

import timebound  # (sets the variant)
import mitsuba as mi

from timebound.scenes import (SceneFormatError, material_to_bsdf, read_nff, read_nff_with_info,
                              to_dict)
from timebound.scenes import nff
from conftest import compare_means, mesh_arrays, meshes, per_seed_means

SPD = Path(__file__).resolve().parents[2] / "shared" / "scenes" / "spd"
SPD_FILES = sorted(SPD.glob("*.nff")) if SPD.is_dir() else []
needs_spd = pytest.mark.skipif(not SPD_FILES, reason=f"SPD scenes not found in {SPD}")

# Ten lines; a body written after it starts on line 11.
HEADER = """b 0.1 0.2 0.3
v
from 0 -10 0
at 0 0 0
up 0 0 1
angle 40
hither 0.01
resolution 16 16
l 0 -10 10
f 1 1 1 1 0 0 0 1
"""


def write(tmp_path, body: str, header: str = HEADER, name: str = "scene.nff") -> Path:
    path = tmp_path / name
    path.write_text(header + body)
    return path




def triangle_areas(arrays) -> np.ndarray:
    """Signed areas along +z (for polygons in the z = const plane)."""
    p = arrays["positions"][arrays["faces"]]
    return 0.5 * np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 2]


def render(scene_dict: dict, size: int, spp: int, max_depth: int = 5) -> np.ndarray:
    scene_dict["sensor"]["film"]["width"] = scene_dict["sensor"]["film"]["height"] = size
    scene_dict["sensor"]["sampler"]["sample_count"] = spp
    scene = mi.load_dict(scene_dict)
    integrator = mi.load_dict({"type": "path", "max_depth": max_depth})
    return np.array(mi.render(scene, integrator=integrator, seed=1))


# --------------------------------------------------------------------------
# The SPD files
# --------------------------------------------------------------------------

def _directive_lines(path: Path) -> dict[str, int]:
    """Count lines by first word, independently of the reader (the SPD
    files have no comments)."""
    counts: dict[str, int] = {}
    for line in path.read_text().split("\n"):
        words = line.split()
        if words:
            counts[words[0]] = counts.get(words[0], 0) + 1
    return counts


@needs_spd
@pytest.mark.parametrize("path", SPD_FILES, ids=[p.name for p in SPD_FILES])
def test_spd_file_converts_and_loads(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # the SPD has no degenerate primitives
        scene_dict, info = read_nff_with_info(path)
    scene = mi.load_dict(scene_dict)

    lines = _directive_lines(path)
    for key in ("s", "c", "p", "pp", "l", "f"):
        assert info.counts[key] == lines.get(key, 0), key
    assert info.dropped == 0
    assert len(scene.shapes()) == info.meshes + info.counts["s"]
    assert len(scene.emitters()) == info.counts["l"]
    assert len(scene.sensors()) == 1
    film = scene.sensors()[0].film()
    resolution = next(l.split()[1:3] for l in path.read_text().split("\n")
                      if l.startswith("resolution"))
    assert list(film.size()) == [int(r) for r in resolution]
    bbox = scene.bbox()
    assert np.all(np.isfinite(np.array(bbox.min))) and np.all(np.isfinite(np.array(bbox.max)))
    assert info.background == tuple(float(x) for x in path.read_text().split("\n")[0].split()[1:4])


@needs_spd
@pytest.mark.parametrize("name", ["teapot.nff", "balls.nff"])
def test_spd_tiny_render_is_finite_and_lit(name):
    image = render(read_nff(SPD / name), size=32, spp=2)
    assert image.shape == (32, 32, 3)
    assert np.all(np.isfinite(image))
    assert image.mean() > 0.02          # lit, not black


@needs_spd
def test_spd_polygon_triangulation_keeps_area():
    """gears' 144-vertex concave faces: the triangles cover the polygon
    exactly (same total area, all wound like the polygon)."""
    text = (SPD / "gears.nff").read_text()
    parser = nff._Parser("gears.nff", text).parse()
    flats = [flat for bucket in parser.buckets.values()
             for (n, _), flat in bucket.polygons.items() if n == 144]
    assert flats
    for flat in flats:
        piece, dropped = nff.polygon_pieces(flat, 144, False)
        verts = np.asarray(flat).reshape(-1, 144, 3)
        centred = verts - verts.mean(axis=1, keepdims=True)
        newell = np.cross(centred, np.roll(centred, -1, axis=1)).sum(axis=1)
        tri = piece.positions[piece.faces]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        polygon = piece.faces[:, 0] // 144
        assert dropped == 0
        assert len(piece.faces) == 142 * len(verts)
        assert np.all(np.einsum("ij,ij->i", cross, newell[polygon]) > 0)
        np.testing.assert_allclose(np.linalg.norm(cross, axis=1).sum(),
                                   np.linalg.norm(newell, axis=1).sum(), rtol=1e-9)


# --------------------------------------------------------------------------
# Geometry from hand-written files
# --------------------------------------------------------------------------

def test_cone_on_one_line_and_on_three_lines_give_the_same_mesh(tmp_path):
    one = to_dict(write(tmp_path, "c 0 0 0 1 0 0 2 0.5\n", name="one.nff"))
    three = to_dict(write(tmp_path, "c\n0 0 0 1   # base\n0 0 2 0.5 # apex\n", name="three.nff"))
    (a,), (b,) = meshes(one), meshes(three)
    a, b = mesh_arrays(a), mesh_arrays(b)
    for key in ("positions", "faces", "normals"):
        np.testing.assert_array_equal(a[key], b[key])

    # And it is the right cone: radius 1 at z = 0 and 0.5 at z = 2, open,
    # with outward facets and normals tilted up by atan(0.5 / 2).
    p, f, n = a["positions"], a["faces"], a["normals"]
    radius = np.hypot(p[:, 0], p[:, 1])
    np.testing.assert_allclose(radius[p[:, 2] < 1], 1.0, rtol=1e-6)
    np.testing.assert_allclose(radius[p[:, 2] > 1], 0.5, rtol=1e-6)
    assert len(f) == 2 * nff.CONE_SEGMENTS
    tri = p[f]
    outward = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centre_radial = tri.mean(axis=1) * [1, 1, 0]
    assert np.all(np.einsum("ij,ij->i", outward, centre_radial) > 0)
    np.testing.assert_allclose(n[:, 2], math.sin(math.atan2(0.5, 2)), rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, rtol=1e-6)


def test_pointed_cone_has_one_triangle_per_facet(tmp_path):
    (mesh,) = meshes(to_dict(write(tmp_path, "c 0 0 0 1 0 0 2 0\n")))
    arrays = mesh_arrays(mesh)
    assert len(arrays["faces"]) == nff.CONE_SEGMENTS
    tri = arrays["positions"][arrays["faces"]]
    areas = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert np.all(areas > 1e-3)


def test_negative_radii_turn_the_surface_inside_out(tmp_path):
    scene_dict = to_dict(write(tmp_path, "c 0 0 0 -1 0 0 2 -1\ns 0 0 5 -2\n"))
    arrays = mesh_arrays(meshes(scene_dict)[0])
    p, f, n = arrays["positions"], arrays["faces"], arrays["normals"]
    radial = p * [1, 1, 0]
    assert np.all(np.einsum("ij,ij->i", n, radial) < 0)
    tri = p[f]
    winding = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.einsum("ij,ij->i", winding, tri.mean(axis=1) * [1, 1, 0]) < 0)
    (sphere,) = [v for k, v in scene_dict.items() if k.startswith("sphere")]
    assert sphere["radius"] == 2 and sphere["flip_normals"] is True


def test_concave_l_polygon_triangulates_to_its_area(tmp_path):
    # An L of three unit squares, counter-clockwise seen from +z.
    body = "p 6\n0 0 0\n2 0 0\n2 1 0\n1 1 0\n1 2 0\n0 2 0\n"
    scene_dict = to_dict(write(tmp_path, body))
    (mesh,) = meshes(scene_dict)
    arrays = mesh_arrays(mesh)
    areas = triangle_areas(arrays)
    assert len(areas) == 4
    assert np.all(areas > 0)                      # all wound like the polygon
    assert areas.sum() == pytest.approx(3.0)
    assert mesh.surface_area()[0] == pytest.approx(3.0, rel=1e-6)
    # No triangle pokes out of the L: every centroid is inside it.
    centroids = arrays["positions"][arrays["faces"]].mean(axis=1)
    assert not np.any((centroids[:, 0] > 1) & (centroids[:, 1] > 1))


def test_concave_polygon_that_a_fan_would_get_wrong(tmp_path):
    # The same L listed from the tip of its short arm, (2, 1), which cannot
    # see (1, 2): a fan from vertex 0 would make a triangle over the notch,
    # wound backwards.
    body = "p 6\n2 1 0\n1 1 0\n1 2 0\n0 2 0\n0 0 0\n2 0 0\n"
    arrays = mesh_arrays(meshes(to_dict(write(tmp_path, body)))[0])
    areas = triangle_areas(arrays)
    assert np.all(areas > 0) and areas.sum() == pytest.approx(3.0)


def test_pp_keeps_its_normals(tmp_path):
    # Normals given unnormalised, the last one tilted; a second patch whose
    # normals point against its winding (as in nurbtst) keeps them.
    body = ("pp 3\n0 0 0 0 0 2\n1 0 0 0 0 2\n0 1 0 0 1 1\n"
            "pp 3\n0 0 1 0 0 -1\n1 0 1 0 0 -1\n0 1 1 0 0 -1\n")
    (mesh,) = meshes(to_dict(write(tmp_path, body)))
    assert mesh.has_vertex_normals()
    arrays = mesh_arrays(mesh)
    s = math.sqrt(0.5)
    expected = [[0, 0, 1], [0, 0, 1], [0, s, s], [0, 0, -1], [0, 0, -1], [0, 0, -1]]
    np.testing.assert_allclose(arrays["normals"], expected, atol=1e-6)


def test_flat_polygons_are_flat_in_a_smooth_mesh(tmp_path):
    # p and pp of one material share a mesh with vertex normals; the p
    # triangle's vertices carry its plane normal.
    body = "p 3\n0 0 0\n1 0 0\n0 0 1\npp 3\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n"
    (mesh,) = meshes(to_dict(write(tmp_path, body)))
    normals = mesh_arrays(mesh)["normals"]
    np.testing.assert_allclose(normals[:3], [[0, -1, 0]] * 3, atol=1e-6)


def test_equal_materials_share_one_mesh(tmp_path):
    tri = "p 3\n0 0 0\n1 0 0\n0 1 0\n"
    red, blue = "f 1 0 0 1 0 0 0 1\n", "f 0 0 1 1 0 0 0 1\n"
    scene_dict, info = read_nff_with_info(write(tmp_path, red + tri + blue + tri + red + tri))
    assert info.meshes == 2 and info.triangles == 3
    assert sorted(m.face_count() for m in meshes(scene_dict)) == [1, 2]


def test_loaded_materials_of_one_kind_share_one_bsdf(tmp_path):
    """``timebound.load`` gives three materials of one kind (diffuse,
    highlight and mirror) one BSDF, and one without a diffuse term its
    own: a wave's graph calls each BSDF object once."""
    tri = "p 3\n0 0 0\n1 0 0\n0 1 0\n"
    body = "".join(f"f {c} 0.7 0.3 {n} 0 1\n" + tri for c, n in
                   (("1 0 0", 5), ("0 1 0", 20), ("0 0 1", 40)))
    path = write(tmp_path, body + "f 1 1 1 0 1 0 0 1\n" + tri)
    scene = timebound.load(path)
    assert len(scene.shapes()) == 4
    assert len({id(shape.bsdf()) for shape in scene.shapes()}) == 2

def _spheres_of_three_kinds(tmp_path) -> Path:
    """Four opaque spheres of one material, a glass one and one turned
    inside out (negative radius)."""
    opaque = "".join(f"s {x} {y} {z} 0.8\n" for x, y, z in
                     ((-2, 0, 0), (0, 0, 0), (2, 0, 0), (0, 2, 1.5)))
    glass = "f 0.6 0.8 1 0.1 0.3 20 0.6 1.5\ns 1 -2 -1.5 0.7\n"
    inside_out = "f 1 0.5 0.2 0.8 0 0 0 1\ns -1.5 -1 -1.8 -0.6\n"
    return write(tmp_path, opaque + glass + inside_out)


def test_opaque_spheres_of_a_material_load_as_one_shape(tmp_path):
    """A wave calls every shape object: the four opaque spheres become one
    ``ellipsoids`` shape; the glass sphere (a ray inside it must find its
    way out) and the inside-out one stay spheres. The reader's dict keeps
    them all."""
    path = _spheres_of_three_kinds(tmp_path)
    names = sorted(shape.class_name() for shape in timebound.load(path).shapes())
    assert names == ["Ellipsoids", "Sphere", "Sphere"]
    assert sum(v.get("type") == "sphere" for v in read_nff(path).values()
               if isinstance(v, dict)) == 6


def test_spheres_as_one_shape_render_the_image_of_the_spheres(tmp_path):
    path = _spheres_of_three_kinds(tmp_path)
    batched, spheres = timebound.load(path), mi.load_dict(read_nff(path))
    seeds = range(8)
    ours = per_seed_means(lambda s: timebound.render(batched, spp=16, seed=s,
                                                     max_depth=6).image, seeds)
    theirs = per_seed_means(lambda s: timebound.render(spheres, spp=16, seed=1000 + s,
                                                       max_depth=6).image, seeds)
    assert ours.mean() > 0.02
    same, figures = compare_means(ours, theirs)
    assert same, figures


def test_image_is_not_mirrored(tmp_path):
    """The camera of HEADER looks along +y with up +z, so NFF-SPEC's right
    vector (at - from) x up is +x: a sphere at +x must land in the right
    half of the image, one at +z in the top half."""
    for centre, region in (("2.5 0 0", np.s_[:, 8:]), ("0 0 2.5", np.s_[:8, :])):
        scene_dict = to_dict(write(tmp_path, f"s {centre} 1\n"))
        image = render(scene_dict, size=16, spp=2, max_depth=2).sum(axis=2)
        inside = image[region].sum()
        assert inside > 0.9 * image.sum() > 0, centre


def test_camera_light_and_background(tmp_path):
    scene_dict, info = read_nff_with_info(write(tmp_path, "s 0 0 0 1\n"))
    sensor = scene_dict["sensor"]
    assert sensor["fov"] == 40 and sensor["fov_axis"] == "smaller"
    assert sensor["near_clip"] == pytest.approx(0.01)
    assert sensor["film"]["width"] == 16 and sensor["film"]["rfilter"]["type"] == "box"
    assert sensor["sampler"] == {"type": "independent", "sample_count": 16}
    assert info.background == (0.1, 0.2, 0.3)
    # One light, the SPD's share sqrt(1) / 2, at any distance.
    (light,) = [v for k, v in scene_dict.items() if k.startswith("light")]
    assert light["type"] == "classic_light" and light["position"] == [0.0, -10.0, 10.0]
    assert light["irradiance"]["value"] == pytest.approx([math.pi * 0.5] * 3)
    # Portable: a point light matched at distance sqrt(200) from 'at'.
    (light,) = [v for k, v in read_nff(write(tmp_path, "s 0 0 0 1\n"), portable=True).items()
                if k.startswith("light")]
    assert light["intensity"]["value"] == pytest.approx([math.pi * 200 * 0.5] * 3)


def test_three_lights_share_the_spd_intensity_and_colour(tmp_path):
    header = HEADER.replace("l 0 -10 10\n", "l 0 0 1\nl 0 0 2 1 0.5 0\nl 0 0 3\n")
    path = write(tmp_path, "s 0 0 0 0.1\n", header=header)
    share = math.sqrt(3) / 6
    lights = [v for k, v in read_nff(path).items() if k.startswith("light")]
    values = [light["irradiance"]["value"] for light in lights]
    assert values == [pytest.approx([math.pi * share * c for c in colour])
                      for colour in ((1, 1, 1), (1, 0.5, 0), (1, 1, 1))]
    lights = [v for k, v in read_nff(path, portable=True).items() if k.startswith("light")]
    values = [light["intensity"]["value"] for light in lights]
    assert values[0] == pytest.approx([math.pi * share] * 3)
    assert values[1] == pytest.approx([math.pi * 4 * share * c for c in (1, 0.5, 0)])
    assert values[2] == pytest.approx([math.pi * 9 * share] * 3)


def test_an_spd_light_lights_alike_at_every_distance(tmp_path):
    """A white Kd = 1 plane facing one light reads 0.5, as in the SPD,
    wherever the light is (a 1/d^2 light would differ 100x between the two;
    the centre pixel's footprint, 0.45 units wide, tilts N.L by under 1%)."""
    for distance in (5, 50):
        header = HEADER.replace("l 0 -10 10\n", f"l 0 -{distance} 0\n")
        body = "f 1 1 1 1 0 0 0 1\np 4\n-50 0 -50\n50 0 -50\n50 0 50\n-50 0 50\n"
        scene = mi.load_dict(read_nff(write(tmp_path, body, header=header)))
        image = np.array(mi.render(scene, spp=4, integrator=mi.load_dict({"type": "path"})))
        centre = image[image.shape[0] // 2, image.shape[1] // 2]
        assert centre == pytest.approx([0.5] * 3, rel=1e-2), distance


def test_hither_zero_gives_a_positive_near_clip(tmp_path):
    scene_dict = to_dict(write(tmp_path, "s 0 0 0 1\n", header=HEADER.replace("hither 0.01",
                                                                                "hither 0")))
    assert 0 < scene_dict["sensor"]["near_clip"] < 0.01
    mi.load_dict(scene_dict)


# --------------------------------------------------------------------------
# Materials
# --------------------------------------------------------------------------

def _eval_normal_incidence(bsdf_dict) -> np.ndarray:
    """The BSDF times cosine for light and view along the normal."""
    bsdf = mi.load_dict(bsdf_dict)
    si = mi.SurfaceInteraction3f()
    si.wi = mi.Vector3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    value = bsdf.eval(mi.BSDFContext(), si, mi.Vector3f(0, 0, 1))
    return np.array(value).ravel()


def test_classic_material_has_every_term_of_the_spd_model():
    colour = (1.0, 0.5, 0.25)
    # W = Kd + Ks + T + 2 Ks / (Shine + 1) = 0.2 + 0.3 + 0 + 0.15 <= 1: as given.
    shiny = material_to_bsdf(colour, 0.2, 0.3, 3, 0, 1)
    assert shiny == {"type": "classic",
                     "diffuse_reflectance": {"type": "rgb", "value": [0.2, 0.1, 0.05]},
                     "highlight_reflectance": 0.3, "exponent": 3.0, "specular_reflectance": 0.3}
    # Along the mirror direction the Phong highlight is Ks / pi, the
    # diffuse term Kd * C / pi (times the cosine, 1 here).
    np.testing.assert_allclose(_eval_normal_incidence(shiny),
                               (np.multiply(colour, 0.2) + 0.3) / math.pi, rtol=1e-5)
    # W = 0.8 + 0.6 + 0.6 + 1.2 / 101 > 1: every weight, the highlight's too,
    # is divided by W; the glass refracts by its ior.
    glass = material_to_bsdf(colour, 0.8, 0.6, 100, 0.6, 1.5)
    w = 2.0 + 1.2 / 101
    assert glass["specular_transmittance"] == pytest.approx(0.6 / w) and glass["ior"] == 1.5
    assert glass["specular_reflectance"] == pytest.approx(0.6 / w)
    assert glass["highlight_reflectance"] == pytest.approx(0.6 / w)
    assert glass["diffuse_reflectance"]["value"][0] == pytest.approx(0.8 / w)
    # Shine below 1 is read as 1 (the BSDF's smallest exponent).
    assert material_to_bsdf(colour, 0, 0.5, 0, 0, 1)["exponent"] == 1.0
    for d in (shiny, glass):
        mi.load_dict(d)
    with pytest.raises(ValueError, match="index of refraction"):
        material_to_bsdf(colour, 0, 0, 1, 0.9, 0)


@needs_spd
def test_no_spd_material_reflects_more_than_it_receives():
    """The SPD teapot's floor (Kd = Ks = 0.5, Shine 4.8) would reflect up to
    1.17 and make a path tracer's estimate diverge; scaled, every material of
    the SPD reflects at most 1: its albedo bound, and the mean sample weight
    of its BSDF from a few directions (within five standard errors)."""
    materials = {tuple(float(x) for x in line.split()[1:9])
                 for path in SPD_FILES for line in path.read_text().splitlines()
                 if line.startswith("f ")}
    rng = np.random.default_rng(2)
    n = 100_000
    for m in materials:
        d = material_to_bsdf(m[0:3], *m[3:8])
        kd = max(d["diffuse_reflectance"]["value"])
        bound = (kd + d.get("specular_reflectance", 0) + d.get("specular_transmittance", 0)
                 + 2 * d.get("highlight_reflectance", 0) / (d.get("exponent", 1) + 1))
        assert bound <= 1 + 1e-9, m
        bsdf = mi.load_dict(d)
        for cos_i in (1.0, 0.5, 0.1):
            si = dr.zeros(mi.SurfaceInteraction3f, n)
            si.wi = mi.Vector3f(math.sqrt(1 - cos_i ** 2), 0, cos_i)
            _, weight = bsdf.sample(mi.BSDFContext(), si, mi.Float(rng.random(n)),
                                    mi.Point2f(rng.random(n), rng.random(n)))
            w = np.array(weight).max(axis=0)
            assert w.mean() <= 1 + 5 * w.std() / math.sqrt(n), (m, cos_i, w.mean())


def test_portable_material_weights_add_up_and_normalise():
    colour = (1.0, 0.5, 0.25)
    # Kd only: reflectance Kd * C.
    np.testing.assert_allclose(_eval_normal_incidence(material_to_bsdf(colour, 0.6, 0, 1, 0, 1, portable=True)),
                               np.multiply(colour, 0.6) / math.pi, rtol=1e-5)
    # Kd + Ks <= 1: the diffuse term keeps its weight Kd.
    mixed = material_to_bsdf(colour, 0.3, 0.5, 3, 0, 1, portable=True)
    assert mixed["type"] == "twosided" and mixed["bsdf"]["weight"] == pytest.approx(0.5 / 0.8)
    np.testing.assert_allclose(_eval_normal_incidence(mixed), np.multiply(colour, 0.3) / math.pi,
                               rtol=1e-5)
    # Kd + Ks + T = 2: everything halves.
    glass = material_to_bsdf(colour, 0.8, 0.6, 100, 0.6, 1.5, portable=True)
    assert glass["type"] == "blendbsdf" and glass["weight"] == pytest.approx(0.3)
    assert glass["bsdf_1"]["type"] == "dielectric" and glass["bsdf_1"]["int_ior"] == 1.5
    np.testing.assert_allclose(_eval_normal_incidence(glass), np.multiply(colour, 0.4) / math.pi,
                               rtol=1e-5)
    # Zero-weight parts are left out; ior is ignored without transmission.
    assert material_to_bsdf(colour, 1, 0, 100000, 0, 0, portable=True)["bsdf"]["type"] == "diffuse"
    assert material_to_bsdf(colour, 0, 0, 1, 0.9, 1.5, portable=True)["type"] == "dielectric"
    assert material_to_bsdf(colour, 0, 0.5, 1, 0, 0, portable=True)["bsdf"]["type"] == "conductor"


# --------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------

BAD = [
    # (body after HEADER, line of the error, fragment of the message)
    ("s 0 0 0\ns 1 1 1 1\n", 11, "expected 4 numbers after 's'"),
    ("# a comment\n\ns 0 0 0   # radius missing\n\ns 1 1 1 1\n", 13, "got 3 before 's' on line 15"),
    ("s 0 abc 0 1\n", 11, "got 'abc'"),
    ("s 0 0 0 1\nq 1 2 3\n", 12, "expected a directive"),
    ("s 0 0 0 1 2\n", 11, "expected a directive"),
    ("p 2\n0 0 0\n1 0 0\n", 11, "at least 3"),
    ("p 3.5\n0 0 0\n1 0 0\n0 1 0\n", 11, "vertex count"),
    ("s 0 nan 0 1\n", 11, "'nan' (numbers must be finite)"),
    ("s 0 0 0 inf\n", 11, "'inf' (numbers must be finite)"),
    ("p 3\n0 0 0\n1 0 -Infinity\n0 1 0\n", 13, "must be finite"),
    ("s 0 0 0 1_0\n", 11, "'1_0'"),
    ("p 4\n0 0 0\n1 0 0\n1 1 0\n\n", 14, "got 9 before the end of the file"),
    ("pp 3\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0\n", 14, "end of the file"),
    ("c\n0 0 0 1\n0 0 1\n", 13, "expected 8 numbers after 'c'"),
    ("l 1 2 3 4\ns 0 0 0 1\n", 11, "3 more numbers after 'l x y z'"),
    ("f 1 1 1 0 0 0 0.5 0\n", 11, "positive index_of_refraction"),
    ("f 1 1 1 1 0 0 0\ns 0 0 0 1\n", 11, "expected 8 numbers after 'f'"),
    ("v\nfrom 0 0 0\n", 11, "second one (the first is on line 2)"),
]


@pytest.mark.parametrize("body,line,fragment", BAD, ids=[f"case{i}" for i in range(len(BAD))])
def test_bad_input_names_file_and_line(tmp_path, body, line, fragment):
    path = write(tmp_path, body, name="broken.nff")
    with pytest.raises(SceneFormatError) as caught:
        read_nff(path)
    message = str(caught.value)
    assert message.startswith(f"{path}:{line}: "), message
    assert "broken.nff" in message and fragment in message, message
    assert caught.value.line == line
    assert isinstance(caught.value, ValueError)


BAD_HEADERS = [
    # (whole file, line, fragment)
    ("b 0 0 0\nv\nfrom 0 0 0\nat 0 0 1\n", 4, "expected 'up' or 'angle'"),
    ("b 0 0 0\nv\nfrom 0 0 0\nat 0 0 1\nup 0 1 0\nangle 40\nresolution 8 8\nl 0 0 0\n", 7,
     "expected 'hither' in the 'v' view block (line 2), got 'l' on line 8"),
    (HEADER.replace("resolution 16 16", "resolution 16.5 16"), 8, "positive integers"),
    (HEADER.replace("angle 40", "angle 180"), 6, "between 0 and 180"),
    (HEADER.replace("up 0 0 1", "up 0 2 0"), 5, "not parallel"),
    (HEADER.replace("at 0 0 0", "at 0 -10 0"), 4, "different from 'from'"),
    ("s 0 0 0 1\n\n", 1, "expected a 'v' view block"),
    ("", 1, "expected a 'v' view block"),
]


@pytest.mark.parametrize("text,line,fragment", BAD_HEADERS,
                         ids=[f"case{i}" for i in range(len(BAD_HEADERS))])
def test_bad_view_names_file_and_line(tmp_path, text, line, fragment):
    path = write(tmp_path, "", header=text, name="view.nff")
    with pytest.raises(SceneFormatError, match=r"view\.nff") as caught:
        read_nff(path)
    assert str(caught.value).startswith(f"{path}:{line}: "), str(caught.value)
    assert fragment in str(caught.value), str(caught.value)


def test_to_dict_rejects_other_suffixes(tmp_path):
    path = tmp_path / "scene.obj"
    path.write_text("v 0 0 0\n")
    with pytest.raises(ValueError, match=r"scene\.obj.*\.nff"):
        to_dict(path)
    upper = write(tmp_path, "s 0 0 0 1\n", name="SCENE.NFF")
    assert to_dict(upper)["type"] == "scene"


# --------------------------------------------------------------------------
# Degenerate geometry
# --------------------------------------------------------------------------

def test_degenerate_primitives_are_dropped_counted_and_warned_once(tmp_path):
    body = ("p 3\n0 0 0\n1 0 0\n2 0 0\n"          # collinear: no area
            "p 4\n0 0 0\n1 0 0\n1 0 0\n0 0 0\n"   # a folded quad: no area
            "s 5 5 5 0\n"                          # zero radius
            "c 0 0 0 0 0 0 1 0\n"                  # both radii zero
            "c 1 1 1 1 1 1 1 2\n"                  # base = apex
            "pp 3\n0 0 0 0 0 1\n0 0 0 0 0 1\n0 0 0 0 0 1\n"
            "s 0 0 0 1\n"                          # the one good primitive
            "p 3\n0 0 0\n1 0 0\n0 1 0\n")          # and another
    with pytest.warns(UserWarning) as caught:
        scene_dict, info = read_nff_with_info(write(tmp_path, body, name="degen.nff"))
    assert len(caught) == 1
    assert "degen.nff" in str(caught[0].message) and "dropped 6" in str(caught[0].message)
    assert info.dropped == 6
    assert info.dropped_by_kind == {"s": 1, "c": 2, "p": 2, "pp": 1}
    assert info.primitives == 8
    scene = mi.load_dict(scene_dict)
    assert len(scene.shapes()) == 2
    (mesh,) = meshes(scene_dict)
    assert mesh.face_count() == 1


def test_clean_file_does_not_warn(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_nff(write(tmp_path, "s 0 0 0 1\np 3\n0 0 0\n1 0 0\n0 1 0\n"))


def test_collinear_vertices_in_a_good_polygon_are_not_dropped(tmp_path):
    # A square with an extra vertex in the middle of one side: one polygon,
    # area 1, no zero-area triangle handed to Mitsuba.
    body = "p 5\n0 0 0\n0.5 0 0\n1 0 0\n1 1 0\n0 1 0\n"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scene_dict, info = read_nff_with_info(write(tmp_path, body))
    areas = triangle_areas(mesh_arrays(meshes(scene_dict)[0]))
    assert info.dropped == 0
    assert np.all(areas > 1e-6) and areas.sum() == pytest.approx(1.0)
