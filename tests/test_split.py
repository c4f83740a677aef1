"""``split_delta``: both delta children traced, the same image converged."""

import mitsuba as mi
import numpy as np
import pytest

import timebound
from conftest import compare_means, front_view, mirror_glass_scene, per_seed_means

SEEDS = range(8)


def _mirror_and_glass() -> mi.Scene:
    """Point and spot light; a sphere that is diffuse, glossy, a mirror and
    refracting glass at once; a dielectric sphere (reflection and
    refraction, both delta)."""
    scene = mirror_glass_scene()
    scene["mirror"]["bsdf"] = {"type": "classic", "diffuse_reflectance": 0.2,
                               "highlight_reflectance": 0.3, "exponent": 5.0,
                               "specular_reflectance": 0.4, "specular_transmittance": 0.3,
                               "ior": 1.3}
    return mi.load_dict(scene)


@pytest.mark.parametrize("policy", ["paths", "weight"])
def test_split_converges_to_path(policy, path_integrator):
    scene = _mirror_and_glass()
    ours = per_seed_means(lambda s: timebound.render(scene, spp=32, seed=s, max_depth=8,
                                                     split_delta=True, policy=policy).image,
                          SEEDS)
    theirs = per_seed_means(lambda s: mi.render(scene, integrator=path_integrator(8), spp=32,
                                                seed=1000 + s), SEEDS)
    same, figures = compare_means(ours, theirs)
    assert same, figures


def test_split_converges_to_whitted():
    scene = _mirror_and_glass()
    ours = per_seed_means(lambda s: timebound.render(scene, spp=32, seed=s, max_depth=8,
                                                     style="whitted", split_delta=True).image,
                          SEEDS)
    theirs = per_seed_means(lambda s: timebound.render(scene, spp=32, seed=100 + s, max_depth=8,
                                                       style="whitted").image, SEEDS)
    same, figures = compare_means(ours, theirs)
    assert same, figures


def _half_mirror_before_a_light() -> mi.Scene:
    """A sheet that reflects half and lets half through, an area light
    behind it, darkness in front: every camera sample sees 0.5 of the
    light's radiance through the sheet and nothing in the mirror."""
    return front_view(
        sheet={"type": "rectangle", "to_world": mi.ScalarTransform4f().scale(3),
               "bsdf": {"type": "classic", "diffuse_reflectance": 0.0,
                        "specular_reflectance": 0.5, "specular_transmittance": 0.5}},
        light={"type": "rectangle", "to_world": mi.ScalarTransform4f().translate([0, 0, -1])
               .scale(3), "emitter": {"type": "area", "radiance": 1.0}})


def test_split_takes_the_choice_out_of_the_noise():
    """Choosing one child at random makes each sample 0 or 1; tracing both
    makes it 0.5 exactly."""
    scene = _half_mirror_before_a_light()
    for style in ("path", "whitted"):
        split = timebound.render(scene, spp=4, split_delta=True, style=style,
                                 reconstruct="none")
        assert np.allclose(split.image, 0.5, atol=1e-6), style
        assert split.report.split_delta
    plain = timebound.render(scene, spp=4, reconstruct="none").image
    assert plain.std() > 0.1 and abs(plain.mean() - 0.5) < 0.1


def test_split_delta_is_a_boolean():
    with pytest.raises(ValueError, match="split_delta: expected true or false"):
        timebound.render(_half_mirror_before_a_light(), spp=1, split_delta="yes")
