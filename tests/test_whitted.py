"""``style="whitted"``: light from the emitters at every hit, rays on only
through delta lobes, the classic BSDF's ambient term. Checked against
Mitsuba's path where the two estimators must agree, and against it where
they must not."""

import numpy as np
import pytest

import mitsuba as mi
import timebound

from conftest import compare_means, envmap_scene, front_view, mirror_glass_scene, per_seed_means

SEEDS = range(8)
SPP = 32


def _whitted(scene, **options):
    return per_seed_means(lambda s: timebound.render(scene, spp=SPP, seed=s, style="whitted",
                                                     **options).image, SEEDS)


def _path(scene, integrator):
    return per_seed_means(lambda s: mi.render(scene, integrator=integrator, spp=SPP,
                                              seed=1000 + s), SEEDS)


def _diffuse_under_point_lights() -> mi.Scene:
    scene = mirror_glass_scene()
    for name, colour in (("mirror", [0.7, 0.3, 0.2]), ("glass", [0.2, 0.5, 0.7])):
        scene[name]["bsdf"] = {"type": "diffuse", "reflectance": {"type": "rgb",
                                                                  "value": colour}}
    return mi.load_dict(scene)


@pytest.mark.parametrize("shadows", ["deferred", "immediate"])
def test_without_delta_lobes_it_is_direct_light(shadows, path_integrator):
    """Diffuse surfaces under point lights: Whitted's image is the direct
    light, which is path's with max_depth 2; and it is not path's full
    image (the comparison sees the interreflection that Whitted leaves out)."""
    scene = _diffuse_under_point_lights()
    ours = _whitted(scene, shadows=shadows)
    same, figures = compare_means(ours, _path(scene, path_integrator(2)))
    assert same, figures
    same, _ = compare_means(ours, _path(scene, path_integrator(8)))
    assert not same


def test_through_delta_lobes_it_is_path():
    """A mirror and a glass sphere under an environment map, nothing smooth:
    every path is a delta chain, which both styles trace alike."""
    scene = envmap_scene()
    scene["ball"]["bsdf"] = {"type": "conductor"}
    scene["glass"] = {"type": "sphere", "center": [1.2, 0.5, 0.5], "radius": 0.5,
                      "bsdf": {"type": "dielectric", "int_ior": 1.5}}
    del scene["floor"]
    scene = mi.load_dict(scene)
    ours = _whitted(scene, max_depth=8)
    theirs = per_seed_means(lambda s: timebound.render(scene, spp=SPP, seed=100 + s,
                                                       max_depth=8).image, SEEDS)
    same, figures = compare_means(ours, theirs)
    assert same, figures


def test_deferred_and_immediate_agree_to_float_precision():
    scene = mi.load_dict(mirror_glass_scene())
    a = timebound.render(scene, spp=8, seed=3, style="whitted", shadows="deferred").image
    b = timebound.render(scene, spp=8, seed=3, style="whitted", shadows="immediate").image
    assert np.abs(a - b).max() <= 1e-5 * max(1.0, float(np.abs(b).max()))
    assert np.abs(b).max() > 0


def test_ambient_is_the_flat_term_of_whitted_only():
    """No light at all: Whitted shows a classic BSDF's ambient colour, exactly;
    path shows black."""
    ambient = [0.3, 0.2, 0.1]
    scene = front_view(glowing={"type": "rectangle", "to_world": mi.ScalarTransform4f().scale(2),
                                "bsdf": {"type": "classic", "diffuse_reflectance": 0.5,
                                         "ambient": {"type": "rgb", "value": ambient}}})
    whitted = timebound.render(scene, spp=4, style="whitted", reconstruct="none")
    assert np.allclose(whitted.image, ambient, rtol=1e-6)
    assert whitted.report.style == "whitted"
    assert np.all(timebound.render(scene, spp=4, reconstruct="none").image == 0)


def test_style_is_validated_everywhere():
    scene = mi.load_dict(mirror_glass_scene(res=4))
    with pytest.raises(ValueError, match="style: expected one of path, whitted"):
        timebound.render(scene, spp=1, style="raytrace")
    integrator = mi.load_dict({"type": "timebound", "style": "whitted"})
    assert "style=whitted" in str(integrator)


def test_background_is_what_whitted_misses_return():
    """An empty view returns the background; a mirror shows it at its
    weight. Only the whitted style takes a background."""
    scene = front_view(mirror={"type": "rectangle", "to_world": mi.ScalarTransform4f().scale(0.5),
                               "bsdf": {"type": "classic", "diffuse_reflectance": 0.0,
                                        "specular_reflectance": 0.25}})
    background = (0.2, 0.4, 0.8)
    image = timebound.render(scene, spp=4, style="whitted", background=background,
                             reconstruct="none").image
    assert np.allclose(image[0, 0], background) and np.allclose(image[4, 4],
                                                                np.multiply(background, 0.25))
    with pytest.raises(ValueError, match="background: only the whitted style"):
        timebound.render(scene, spp=1, background=background)
    with pytest.raises(ValueError, match="three finite numbers"):
        timebound.render(scene, spp=1, style="whitted", background=(1, float("nan"), 0))


def _floor_under_a_sheet(transmittance: float) -> mi.Scene:
    """A floor seen from above; between it and a point light, out of view, a
    sheet that lets ``transmittance`` straight through (or an opaque one)."""
    look = mi.ScalarTransform4f().look_at(origin=[0, 5, 0], target=[0, 0, 0], up=[0, 0, 1])
    sheet_bsdf = ({"type": "classic", "diffuse_reflectance": 0.3,
                   "specular_transmittance": transmittance}
                  if transmittance > 0 else {"type": "diffuse"})
    return mi.load_dict({
        "type": "scene",
        "sensor": {"type": "orthographic", "to_world": look @ mi.ScalarTransform4f().scale(2),
                   "film": {"type": "hdrfilm", "width": 8, "height": 8,
                            "rfilter": {"type": "box"}}},
        "floor": {"type": "rectangle",
                  "to_world": mi.ScalarTransform4f().rotate([1, 0, 0], -90).scale(4),
                  "bsdf": {"type": "diffuse"}},
        # Above the camera, so that no camera ray meets it; large, so that it
        # shadows the whole view.
        "sheet": {"type": "rectangle",
                  "to_world": mi.ScalarTransform4f().translate([0, 6, 0])
                  .rotate([1, 0, 0], 90).scale(20),
                  "bsdf": sheet_bsdf},
        "light": {"type": "point", "position": [0, 8, 0], "intensity": 50.0},
    })


@pytest.mark.parametrize("shadows", ["deferred", "immediate"])
def test_shadows_of_transparent_classic_surfaces_are_filtered(shadows):
    """Whitted's shadow rays pass a straight-through surface dimmed by its
    transmittance (Tachyon's filtered shadows); an opaque one blocks; path
    keeps Mitsuba's rule (a delta lobe casts a full shadow)."""
    lit = timebound.render(_floor_under_a_sheet(1.0), spp=4, style="whitted", shadows=shadows,
                           reconstruct="none").image
    dimmed = timebound.render(_floor_under_a_sheet(0.4), spp=4, style="whitted",
                              shadows=shadows, reconstruct="none").image
    blocked = timebound.render(_floor_under_a_sheet(0.0), spp=4, style="whitted",
                               shadows=shadows, reconstruct="none").image
    assert lit.min() > 0
    np.testing.assert_allclose(dimmed, 0.4 * lit, rtol=1e-5)
    assert np.all(blocked == 0)
    path = timebound.render(_floor_under_a_sheet(0.4), spp=4, shadows=shadows,
                            max_depth=2, reconstruct="none").image
    assert np.all(path == 0)


def test_the_analysis_names_the_classic_terms_whitted_draws():
    assert timebound.analyze(_floor_under_a_sheet(0.4)).classic_terms == ["straight-through"]
    assert timebound.analyze(_floor_under_a_sheet(0.0)).classic_terms == []
    glowing = front_view(glowing={"type": "rectangle",
                                  "bsdf": {"type": "classic", "ambient": 0.2}})
    assert timebound.analyze(glowing).classic_terms == ["ambient"]
