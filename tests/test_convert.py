"""``timebound convert``: a scene file of another renderer as Mitsuba XML
that Mitsuba renders alone, the same scene as the reader's dict."""

import subprocess
import sys
import warnings
from pathlib import Path

import mitsuba as mi
import numpy as np
import pytest

import timebound  # noqa: F401  (variant, classic BSDF)
from timebound.cli import main as cli
from timebound.scenes import SceneFormatError, to_dict_with_info
from timebound.scenes.mitsuba_xml import convert

SHARED = Path(__file__).resolve().parents[2] / "shared" / "scenes"

NFF = """v
from 0 1 5
at 0 0 0
up 0 1 0
angle 40
hither 0.1
resolution 24 16
b 0.1 0.1 0.2
l 4 5 6
f 0.9 0.4 0.2 0.6 0.3 20 0 1
s 0 0 0 1
f 0.8 0.8 0.8 0.5 0 0 0.4 1.3
p 4
-4 -1 -4
-4 -1 4
4 -1 4
4 -1 -4
"""

AC3D = """AC3Db
MATERIAL "red" rgb 0.8 0.1 0.1  amb 0.2 0.2 0.2  emis 0 0 0  spec 0 0 0  shi 10  trans 0
MATERIAL "lamp" rgb 1 1 1  amb 0 0 0  emis 4 4 4  spec 0 0 0  shi 10  trans 0
OBJECT world
kids 2
OBJECT poly
name "quad"
numvert 4
-1 -1 0
1 -1 0
1 1 0
-1 1 0
numsurf 1
SURF 0x20
mat 0
refs 4
0 0 0
1 0 0
2 0 0
3 0 0
kids 0
OBJECT poly
name "lamp"
loc 0 0 2
numvert 3
-0.3 -0.3 0
0.3 -0.3 0
0 0.3 0
numsurf 1
SURF 0x20
mat 1
refs 3
0 0 0
2 0 0
1 0 0
kids 0
"""


def _render(scene: mi.Scene) -> np.ndarray:
    return np.array(mi.render(scene, spp=2, seed=3))


def _reader_scene(path, **options) -> mi.Scene:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene, info = to_dict_with_info(path, **options)
    scene["integrator"] = {"type": "path", "max_depth": int(getattr(info, "max_depth", -1))}
    return mi.load_dict(scene)


def _files(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("name, text, options", [
    ("scene.nff", NFF, {}), ("model.ac", AC3D, {"resolution": (24, 16)})])
def test_the_xml_renders_what_the_reader_reads(tmp_path, name, text, options):
    source = _files(tmp_path, name, text)
    out = convert(source, tmp_path / "out" / "scene.xml", **options)
    if name.endswith(".nff"):
        options = {"portable": True}
    assert out.exists() and any((tmp_path / "out" / "scene_meshes").glob("*.ply"))
    converted = _render(mi.load_file(str(out)))
    np.testing.assert_allclose(converted, _render(_reader_scene(source, **options)),
                               atol=1e-5)
    assert converted.max() > 0


def test_mitsuba_alone_renders_it(tmp_path):
    """A process that never imports timebound loads and renders the file."""
    out = convert(_files(tmp_path, "scene.nff", NFF), tmp_path / "scene.xml")
    code = ("import mitsuba as mi; mi.set_variant('scalar_rgb'); "
            f"img = mi.render(mi.load_file({str(out)!r}), spp=1); print(img.shape)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert "(16, 24, 3)" in done.stdout


def test_classic_keeps_the_classic_bsdf(tmp_path):
    source = _files(tmp_path, "scene.nff", NFF)
    out = convert(source, tmp_path / "classic.xml", portable=False)
    assert 'type="classic"' in out.read_text()
    np.testing.assert_allclose(_render(mi.load_file(str(out))), _render(_reader_scene(source)),
                               atol=1e-5)


@pytest.mark.skipif(not (SHARED / "tachyon" / "2balls.dat").exists(),
                    reason="Tachyon's example scenes not found")
def test_image_maps_are_written_beside_it(tmp_path):
    with pytest.warns(UserWarning, match="standard BSDFs cannot express .* AMBIENT"):
        out = convert(SHARED / "tachyon" / "2balls.dat", tmp_path / "2balls.xml")
    assert any((tmp_path / "2balls_textures").glob("*.exr"))
    ours, theirs = (_render(mi.load_file(str(out))),
                    _render(_reader_scene(SHARED / "tachyon" / "2balls.dat", portable=True)))
    assert abs(ours.mean() - theirs.mean()) < 1e-4 * theirs.mean()
    assert np.mean(np.abs(ours - theirs) > 1e-3) < 1e-3


def test_a_bad_file_writes_nothing_and_the_cli_says_why(tmp_path, capsys):
    source = _files(tmp_path, "bad.nff", NFF.replace("s 0 0 0 1", "s 0 0 zero 1"))
    with pytest.raises(SceneFormatError, match="bad.nff:11"):
        convert(source, tmp_path / "bad.xml")
    assert cli(["convert", str(source), str(tmp_path / "bad.xml")]) == 2
    assert "bad.nff:11" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.nff"]
    good = _files(tmp_path, "good.nff", NFF)
    assert cli(["convert", str(good), str(tmp_path / "good.xml")]) == 0
    assert (tmp_path / "good.xml").exists()


def test_every_light_of_tachyon_converts(tmp_path):
    """Point, spot and directional lights, attenuated or not, in both
    mappings."""
    body = ("BEGIN_SCENE\nRESOLUTION 8 8\nCAMERA ZOOM 1 ASPECTRATIO 1 ANTIALIASING 0 "
            "RAYDEPTH 3 CENTER 0 0 -5 VIEWDIR 0 0 1 UPDIR 0 1 0 END_CAMERA\n"
            "LIGHT CENTER 0 3 -3 RAD 0 ATTENUATION CONSTANT 0 LINEAR 0.5 QUADRATIC 0 "
            "COLOR 1 1 1\n"
            "SPOTLIGHT CENTER 0 0 -5 RAD 0 DIRECTION 0 0 1 FALLOFF_START 10 FALLOFF_END 20 "
            "COLOR 0.5 0.5 0.5\n"
            "DIRECTIONAL_LIGHT DIRECTION 0 -1 1 COLOR 0.3 0.3 0.3\n"
            "SPHERE CENTER 0 0 0 RAD 1 TEXTURE AMBIENT 0 DIFFUSE 0.8 SPECULAR 0 OPACITY 1 "
            "COLOR 1 1 1 TEXFUNC 0\nEND_SCENE\n")
    source = _files(tmp_path, "lights.dat", body)
    for portable in (True, False):
        with warnings.catch_warnings():
            # Mitsuba's point light cannot fall off linearly (portable warns).
            warnings.simplefilter("ignore")
            out = convert(source, tmp_path / f"lights-{portable}.xml", portable=portable)
        scene = mi.load_file(str(out))
        assert len(scene.emitters()) == 3
        ours, theirs = _render(scene), _render(_reader_scene(source, portable=portable))
        np.testing.assert_allclose(ours, theirs, atol=1e-5)
        assert ours.max() > 0
