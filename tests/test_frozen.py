"""Frozen whole-path waves (timebound.frozen) render what traced ones do."""

import gc
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mitsuba as mi
import timebound
from timebound import classic, frozen, identity

from conftest import front_view, mirror_glass_scene
from test_analysis import _ball_in_view


def _both_ways(monkeypatch, scene, **options):
    """The render traced and frozen (same seed): (image, samples of each pixel
    in the statistics, report) for each."""
    out = {}
    for enabled in (False, True):
        monkeypatch.setattr(frozen, "ENABLED", enabled)
        result = timebound.render(scene, seed=5, **options)
        samples = None if result.features is None else result.features.samples
        out[enabled] = (result.image, samples, result.report)
    return out[False], out[True]


def _shared_classic_scene():
    """Classic materials seen through a perspective camera (Mitsuba's
    orthographic one, as the thinlens one, cannot be recorded): two of one
    kind, shared (a MaterialTable, which Dr.Jit must traverse), one with
    Tachyon's wood, one transmitting; a classic light beside Mitsuba's."""
    spec = mirror_glass_scene(16)
    phong = {"type": "classic", "highlight_reflectance": 0.2, "exponent": 8.0}
    spec["mirror"]["bsdf"] = {**phong, "diffuse_reflectance": {"type": "rgb",
                                                               "value": [0.7, 0.2, 0.1]}}
    spec["glass"]["bsdf"] = {**phong, "diffuse_reflectance": 0.3}
    spec["floor"]["bsdf"] = {"type": "classic", "diffuse_reflectance": {
        "type": "tachyon_wood", "scale": [0.2, 0.2, 0.2]}}
    spec["pane"] = {"type": "rectangle", "to_world": mi.ScalarTransform4f().translate(
        [0, 0.8, 1.8]).scale(0.5), "bsdf": {"type": "classic", "diffuse_reflectance": 0.1,
                                            "specular_transmittance": 0.8, "ior": 1.0}}
    spec["light1"] = {"type": "classic_light", "position": [-2, 4, 3],
                      "irradiance": {"type": "rgb", "value": 3.0}}
    scene = mi.load_dict(spec)
    assert classic.share_materials(scene) == 2
    return scene


@pytest.mark.parametrize("make", [lambda: mi.load_dict(mirror_glass_scene(16)),
                                  _shared_classic_scene], ids=["native", "classic"])
def test_a_frozen_wave_renders_what_a_traced_one_does(monkeypatch, make):
    """Waves of 200 lanes on a film of 256 pixels, some ending a pass, the
    last smaller: the same image to float rounding, with and without the
    primary features (and, with them, the same samples in each pixel)."""
    scene = make()
    refused = dict(frozen.refused)
    for method in ("none", "filter"):
        traced, replayed = _both_ways(monkeypatch, scene, spp=5, wave_size=200,
                                      reconstruct=method)
        assert replayed[2].waves == traced[2].waves >= 6
        if method == "filter":
            np.testing.assert_array_equal(replayed[1], traced[1])
        scale = float(np.abs(traced[0]).max())
        assert scale > 0
        np.testing.assert_allclose(replayed[0], traced[0], rtol=0, atol=1e-5 * scale)
    assert frozen.refused == refused            # (recorded, not traced after a refusal)


def test_later_renders_replay_the_recording(monkeypatch):
    monkeypatch.setattr(frozen, "ENABLED", True)
    scene = mi.load_dict(mirror_glass_scene(16))
    first = timebound.render(scene, spp=4, wave_size=200, reconstruct="none").report
    again = timebound.render(scene, spp=4, wave_size=200, seed=3, reconstruct="none").report
    assert first.waves_recorded >= 1
    assert again.waves >= 5 and again.waves_recorded == 0


def test_a_scene_dr_jit_cannot_record_is_traced_and_its_first_wave_undone(monkeypatch):
    """Mitsuba's thinlens sensor hides its aperture radius from Dr.Jit: the
    recording is refused after part of the wave ran. The wave is undone
    (each sample counted once) and traced, and so are the later ones."""
    spec = _ball_in_view(None)
    spec["sensor"].update(type="thinlens", aperture_radius=0.05, focus_distance=6)
    scene = mi.load_dict(spec)
    traced, replayed = _both_ways(monkeypatch, scene, spp=2, wave_size=1000,
                                  reconstruct="filter")
    assert any("not specified as an input" in why for why in frozen.refused.values())
    np.testing.assert_array_equal(replayed[1], traced[1])
    np.testing.assert_allclose(replayed[0], traced[0], rtol=0, atol=1e-6)


def _lone_ball(radius: float) -> mi.Scene:
    return front_view(16, ball={"type": "sphere", "radius": radius},
                      lamp={"type": "point", "position": [0, 0, 3],
                            "intensity": {"type": "rgb", "value": 10.0}})


def test_a_new_scene_never_replays_a_dead_scenes_recording(monkeypatch):
    """Scenes of the same kinds of objects, each dropped before the next is
    made (Python may give the next one the same id): each renders its own
    image, and the module holds no more than the scene last rendered."""
    monkeypatch.setattr(frozen, "ENABLED", True)
    for radius in (0.3, 0.6, 0.9):
        scene = _lone_ball(radius)
        image = timebound.render(scene, spp=2, reconstruct="none").image
        lit = float((image.max(axis=-1) > 0).mean())
        expected = np.pi * radius ** 2 / 4                  # the ball's share of the view
        assert abs(lit - expected) < 0.1, (radius, lit, expected)
        del scene
        gc.collect()
    scene = _lone_ball(0.5)
    timebound.render(scene, spp=1, reconstruct="none")
    assert len(identity._scenes) == 1


_ON_ANOTHER_THREAD_COUNT = """
import sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import mitsuba as mi
import timebound
from timebound import frozen
from conftest import mirror_glass_scene

scene = mi.load_dict(mirror_glass_scene(16))
def render(threads, seed):
    return timebound.render(scene, spp=2, seed=seed, threads=threads, wave_size=200,
                            reconstruct="none").image
render(1, 0)
replayed = render(2, 1)
frozen.ENABLED = False
traced = render(2, 1)
print(float(np.abs(replayed - traced).max() / np.abs(traced).max()))
"""


def test_waves_recorded_on_one_thread_are_not_replayed_on_two():
    """A recording made on one thread and replayed on two wrote out of
    bounds (a segmentation fault, so the renders run in a process of their
    own): the thread count is part of the key, and the image is the traced
    one."""
    done = subprocess.run([sys.executable, "-c", _ON_ANOTHER_THREAD_COUNT,
                           str(Path(__file__).parent)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert float(done.stdout.split()[-1]) < 1e-5


def test_waves_that_splat_with_atomics_render_the_same_image(monkeypatch):
    """Waves of "paths-local" (``splats='local'``: atomic splats, a
    recording of their own) render what waves of "paths" do, to float
    rounding (the order of the sums within a pixel differs), and leave
    Dr.Jit's threshold as it was."""
    import drjit as dr
    scene = mi.load_dict(mirror_glass_scene(16))
    options = dict(spp=6, wave_size=200, seed=5)
    expanded = timebound.render(scene, splats="expanded", **options)
    seen = []
    paths_wave = frozen.paths_wave

    def spy(stages, rank, local_splats=False):
        seen.append((local_splats, dr.expand_threshold()))
        return paths_wave(stages, rank, local_splats)
    monkeypatch.setattr(frozen, "paths_wave", spy)
    threshold = dr.expand_threshold()
    recorded = frozen.recordings()
    local = timebound.render(scene, splats="local", **options)
    assert frozen.recordings() > recorded
    assert dr.expand_threshold() == threshold
    assert seen and all(flag and traced_with == 0 for flag, traced_with in seen)
    assert local.report.samples_traced == expanded.report.samples_traced == 6 * 16 * 16
    assert np.abs(local.image - expanded.image).max() <= 1e-5 * max(1.0, float(expanded.image.max()))
