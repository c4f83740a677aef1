"""The classic shading model (``<bsdf type="classic">``) is a proper BSDF:
sampling matches its pdf, its sample weights are eval / pdf, its delta
lobes go where and weigh what the model says, and path tracers converge on
it alike. The classic light (``<emitter type="classic_light">``) is
Mitsuba's point and spot light where their falloff is the same."""

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest
from mitsuba.chi2 import BSDFAdapter, ChiSquareTest, SphericalDomain

import timebound  # noqa: F401  (registers the BSDF)
from conftest import compare_means, front_view, mirror_glass_scene, per_seed_means

N = 200_000

SMOOTH = {
    "diffuse": {"diffuse_reflectance": 0.6},
    "phong": {"highlight_reflectance": 0.5, "exponent": 3.0},
    "blinn": {"highlight_reflectance": 0.5, "exponent": 8.0, "highlight": "blinn"},
    "diffuse + phong": {"diffuse_reflectance": 0.3, "highlight_reflectance": 0.5,
                        "exponent": 20.0},
    "every lobe": {"diffuse_reflectance": 0.3, "highlight_reflectance": 0.2, "exponent": 10.0,
                   "specular_reflectance": 0.2, "specular_transmittance": 0.3, "ior": 1.5},
}

#: Incident directions: front, back (two-sided), grazing.
WI = {"front": (0.3, 0.2, 0.9), "back": (0.3, 0.2, -0.9), "grazing": (0.99, 0.0, 0.1)}


def _unit(v):
    v = np.asarray(v, float)
    return [float(x) for x in v / np.linalg.norm(v)]


def _bsdf(**params):
    return mi.load_dict({"type": "classic", "diffuse_reflectance": 0.0, **params})


def _si(wi, n=N):
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*_unit(wi))
    return si


def _samples(n=N, seed=3):
    rng = np.random.default_rng(seed)
    return mi.Float(rng.random(n)), mi.Point2f(rng.random(n), rng.random(n))


@pytest.mark.parametrize("case", SMOOTH)
@pytest.mark.parametrize("side", WI)
def test_sampling_matches_the_pdf(case, side):
    """Pearson's chi-square test of Mitsuba's own BSDF test suite, on the
    smooth lobes (the delta ones have no density)."""
    ctx = mi.BSDFContext()
    ctx.type_mask = +mi.BSDFFlags.Smooth
    sample, pdf = BSDFAdapter("classic", {"type": "classic", "diffuse_reflectance": 0.0,
                                          **SMOOTH[case]}, wi=_unit(WI[side]), ctx=ctx)
    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=3)
    assert test.run(), test.messages


@pytest.mark.parametrize("case", SMOOTH)
def test_sample_weight_is_eval_over_pdf_and_eval_pdf_agrees(case):
    bsdf = _bsdf(**SMOOTH[case])
    ctx, si = mi.BSDFContext(), _si(WI["front"])
    bs, weight = bsdf.sample(ctx, si, *_samples())
    smooth = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Smooth)
    value, pdf = bsdf.eval_pdf(ctx, si, bs.wo, smooth)
    expected = dr.select(smooth & (pdf > 0), value / pdf, 0.0)
    assert np.allclose(np.array(dr.select(smooth, weight, 0.0)), np.array(expected), rtol=1e-4,
                       atol=1e-6)
    assert np.allclose(np.array(dr.select(smooth, bs.pdf, 0.0)), np.array(pdf), rtol=1e-5)
    assert np.allclose(np.array(value), np.array(bsdf.eval(ctx, si, bs.wo, smooth)))
    assert np.allclose(np.array(pdf), np.array(bsdf.pdf(ctx, si, bs.wo, smooth)))


def test_expected_weight_is_the_albedo():
    """E[sample weight] = Kd + Ks + T + the highlight's albedo, with the
    highlight's albedo integrated independently (uniform directions)."""
    params = SMOOTH["every lobe"]
    bsdf = _bsdf(**params)
    ctx, si = mi.BSDFContext(), _si(WI["front"])
    _, weight = bsdf.sample(ctx, si, *_samples())
    w = np.array(weight)[0]
    rng = np.random.default_rng(5)
    wo = mi.warp.square_to_uniform_sphere(mi.Point2f(rng.random(N), rng.random(N)))
    highlight = _bsdf(highlight_reflectance=params["highlight_reflectance"],
                      exponent=params["exponent"])
    h = np.array(highlight.eval(ctx, si, wo))[0] * 4 * math.pi
    expected = (params["diffuse_reflectance"] + params["specular_reflectance"]
                + params["specular_transmittance"] + h.mean())
    sigma = math.sqrt(w.var() / N + h.var() / N)
    assert abs(w.mean() - expected) < 5 * sigma, (w.mean(), expected, sigma)


def test_mirror_reflects_with_weight_ks_from_either_side():
    bsdf = _bsdf(specular_reflectance=0.7)
    for wi in (WI["front"], WI["back"]):
        si = _si(wi, 4)
        bs, weight = bsdf.sample(mi.BSDFContext(), si, *_samples(4))
        local = np.array(si.wi)
        assert np.allclose(np.array(bs.wo), local * np.array([[-1], [-1], [1]]), atol=1e-6)
        assert np.allclose(np.array(weight), 0.7) and np.all(np.array(bs.pdf) == 1.0)
        assert np.all(np.array(bs.sampled_type) == int(mi.BSDFFlags.DeltaReflection))


def test_transmission_goes_straight_through_or_refracts_by_snell():
    straight = _bsdf(specular_transmittance=0.4)
    si = _si(WI["front"], 4)
    bs, weight = straight.sample(mi.BSDFContext(), si, *_samples(4))
    assert np.allclose(np.array(bs.wo), -np.array(si.wi), atol=1e-6)
    assert np.allclose(np.array(weight), 0.4)

    glass = _bsdf(specular_transmittance=1.0, ior=1.5)
    for wi, eta in ((WI["front"], 1.5), ((0.3, 0.2, -0.9), 1 / 1.5)):
        si = _si(wi, 4)
        bs, weight = glass.sample(mi.BSDFContext(), si, *_samples(4))
        wi_l, wo_l = np.array(si.wi)[:, 0], np.array(bs.wo)[:, 0]
        sin_i, sin_t = np.hypot(wi_l[0], wi_l[1]), np.hypot(wo_l[0], wo_l[1])
        assert sin_i == pytest.approx(eta * sin_t, rel=1e-5)
        assert np.sign(wo_l[2]) == -np.sign(wi_l[2])  # it crosses the surface
        assert np.allclose(np.array(weight), 1.0)
    # From inside at a grazing angle: total internal reflection, nothing.
    bs, weight = glass.sample(mi.BSDFContext(), _si((0.9, 0.0, -0.2), 4), *_samples(4))
    assert np.all(np.array(weight) == 0) and np.all(np.array(bs.pdf) == 0)


def test_the_context_selects_lobes_with_their_full_weight():
    """With one lobe allowed (by type or by component), it is sampled with
    probability one, so a caller that splits lobes gets each one's full
    weight."""
    bsdf = _bsdf(**SMOOTH["every lobe"])
    assert bsdf.component_count() == 4
    si = _si(WI["front"], 8)
    for flag, expected in ((mi.BSDFFlags.DeltaReflection, 0.2),
                           (mi.BSDFFlags.DeltaTransmission, 0.3)):
        ctx = mi.BSDFContext()
        ctx.type_mask = +flag
        bs, weight = bsdf.sample(ctx, si, *_samples(8))
        assert np.allclose(np.array(weight), expected)
        assert np.all(np.array(bs.sampled_type) == int(flag))
    ctx = mi.BSDFContext()
    ctx.component = 2  # the mirror: components are diffuse, highlight, mirror, transmission
    bs, weight = bsdf.sample(ctx, si, *_samples(8))
    assert np.allclose(np.array(weight), 0.2)
    ctx.type_mask = +mi.BSDFFlags.Delta
    assert np.all(np.array(bsdf.eval(ctx, si, mi.Vector3f(0, 0, 1))) == 0)


def test_diffuse_reflectance_is_the_diffuse_lobe_alone():
    """What reconstruction demodulates by: Kd·C, not the highlight too."""
    bsdf = _bsdf(diffuse_reflectance=0.3, highlight_reflectance=0.5, exponent=2.0)
    si = _si(WI["front"], 1)
    assert np.allclose(np.array(bsdf.eval_diffuse_reflectance(si)), 0.3)


def test_flags_list_only_the_lobes_present():
    flags = _bsdf(diffuse_reflectance=0.5, specular_reflectance=0.5).flags()
    assert mi.has_flag(flags, mi.BSDFFlags.DiffuseReflection)
    assert mi.has_flag(flags, mi.BSDFFlags.DeltaReflection)
    assert not mi.has_flag(flags, mi.BSDFFlags.Glossy)
    assert not mi.has_flag(flags, mi.BSDFFlags.Transmission)


@pytest.mark.parametrize("params, field", [({"exponent": 0.5}, "exponent"),
                                           ({"exponent": float("nan")}, "exponent"),
                                           ({"highlight": "cook"}, "highlight"),
                                           ({"ior": 0.0}, "ior")])
def test_bad_parameters_are_named(params, field):
    with pytest.raises(Exception, match=field):
        _bsdf(**params)


def test_the_values_a_classic_object_is_made_with_are_one_value_and_read_only():
    """Dr.Jit's traversal of a frozen wave's inputs visits each value of a
    Python object's ``__dict__``: the numbers and names are held as one
    (equal, and hashed, by value), and cannot change after construction,
    which a recording holding them as constants would not see."""
    bsdf = _bsdf(diffuse_reflectance=0.5, highlight_reflectance=0.2, exponent=12.0)
    light = mi.load_dict({"type": "classic_light", "position": [1, 2, 3], "quadratic": 1.0,
                          "direction": [0, -1, 0]})
    wood = mi.load_dict({"type": "tachyon_wood", "center": [1, 0, 0], "scale": [2, 2, 2]})
    for obj in (bsdf, light, wood):
        plain = [k for k, v in vars(obj).items()
                 if not dr.is_array_v(v) and not isinstance(v, (mi.Object, dict))
                 and v is not None and k != "fixed"]
        assert plain == [], (type(obj).__name__, plain)
    assert bsdf.exponent == 12.0 and bsdf.present == ("diffuse", "highlight")
    assert light.attenuation == (1.0, 0.0, 1.0) and light.spot
    assert list(light.scalar_position) == [1, 2, 3] and list(wood.scale) == [2, 2, 2]
    with pytest.raises(AttributeError):
        bsdf.exponent = 3.0
    with pytest.raises(AttributeError, match="constructor"):
        bsdf.fixed.exponent = 3.0
    again = _bsdf(diffuse_reflectance=0.5, highlight_reflectance=0.2, exponent=12.0)
    assert again.fixed == bsdf.fixed and hash(again.fixed) == hash(bsdf.fixed)
    assert _bsdf(diffuse_reflectance=0.5, highlight_reflectance=0.2,
                 exponent=13.0).fixed != bsdf.fixed


def test_path_and_timebound_converge_alike_on_classic_materials(path_integrator):
    """Every lobe under point lights and a spot, glass refracting: the
    converged images of Mitsuba's path and of timebound agree."""
    scene_dict = mirror_glass_scene()
    scene_dict["mirror"]["bsdf"] = {"type": "classic", "diffuse_reflectance": 0.2,
                                    "highlight_reflectance": 0.4, "exponent": 12.0,
                                    "specular_reflectance": 0.5}
    scene_dict["glass"]["bsdf"] = {"type": "classic", "diffuse_reflectance": 0.1,
                                   "highlight_reflectance": 0.3, "exponent": 4.0,
                                   "highlight": "blinn", "specular_transmittance": 0.8,
                                   "ior": 1.5}
    scene = mi.load_dict(scene_dict)
    seeds, spp = range(8), 32
    ours = per_seed_means(lambda s: timebound.render(scene, spp=spp, seed=s,
                                                     max_depth=8).image, seeds)
    theirs = per_seed_means(lambda s: mi.render(scene, integrator=path_integrator(8), spp=spp,
                                                seed=1000 + s), seeds)
    same, figures = compare_means(ours, theirs)
    assert same, figures


def _box_lit_by(light: dict) -> np.ndarray:
    scene = mi.cornell_box()
    del scene["light"]
    scene["sensor"]["film"].update(width=16, height=16)
    scene["lamp"] = light
    return np.array(mi.render(mi.load_dict(scene), spp=16, seed=1))


def test_classic_light_with_quadratic_falloff_is_mitsubas_point_and_spot():
    """1 / d^2 falloff makes it exactly Mitsuba's point light, and with a
    direction exactly its spot (the same linear fall in angle)."""
    quadratic = {"constant": 0.0, "quadratic": 1.0}
    ours = _box_lit_by({"type": "classic_light", "position": [0, 0.5, 0.5],
                        "irradiance": 2.0, **quadratic})
    theirs = _box_lit_by({"type": "point", "position": [0, 0.5, 0.5], "intensity": 2.0})
    assert ours.max() > 0 and np.allclose(ours, theirs, rtol=1e-5, atol=1e-7)
    ours = _box_lit_by({"type": "classic_light", "position": [0, 0.9, 0], "direction": [0, -1, 0],
                        "cutoff_angle": 30.0, "beam_width": 20.0, **quadratic})
    theirs = _box_lit_by({"type": "spot", "cutoff_angle": 30.0, "beam_width": 20.0,
                          "to_world": mi.ScalarTransform4f().look_at(
                              origin=[0, 0.9, 0], target=[0, 0, 0], up=[0, 0, 1])})
    assert ours.max() > 0 and np.allclose(ours, theirs, rtol=1e-5, atol=1e-7)


def test_classic_light_refuses_what_it_cannot_be():
    with pytest.raises(Exception, match="constant, linear and quadratic"):
        mi.load_dict({"type": "classic_light", "constant": 0.0})
    with pytest.raises(Exception, match="direction must not be zero"):
        mi.load_dict({"type": "classic_light", "direction": [0, 0, 0]})
    light = mi.load_dict({"type": "classic_light"})
    with pytest.raises(Exception, match="emits no rays"):
        light.sample_ray(0.0, 0.5, mi.Point2f(0.5), mi.Point2f(0.5))


def test_tachyon_wood_has_forty_light_rings_in_sixty():
    """Rings about the y axis, the ring coordinate rounded: radii 0-39.5
    light, 39.5-59.5 black (on the plane x = 0 the angle term vanishes)."""
    wood = mi.load_dict({"type": "tachyon_wood", "center": [0, 0, 0], "scale": [1, 1, 1],
                         "weight": 0.5})
    si = dr.zeros(mi.SurfaceInteraction3f, 4)
    si.p = mi.Point3f(0.0, 0.0, mi.Float([10.0, 39.0, 40.0, 61.0]))
    colours = np.array(wood.eval(si)).T
    light = 0.5 * np.array([0.8, 1.0, 0.2])
    np.testing.assert_allclose(colours, [light, light, [0, 0, 0], light], rtol=1e-6)
    assert wood.mean() == pytest.approx(0.5 * (2.0 / 3.0) * (2.0 / 3.0))
    with pytest.raises(Exception, match="scale must not be zero"):
        mi.load_dict({"type": "tachyon_wood", "scale": [1, 0, 1]})


def _six_materials(res: int = 12, first=(0.7, 0.2, 0.1)) -> mi.Scene:
    """Six spheres under a point light: three classic materials of one kind
    (diffuse + Phong, different colours and exponents), one of them a second
    time, two mirrors of one kind, one with an ambient term (a kind of its
    own) and one with Tachyon's wood (a varying texture)."""
    materials = [
        {"diffuse_reflectance": {"type": "rgb", "value": list(first)},
         "highlight_reflectance": 0.2, "exponent": 5.0},
        {"diffuse_reflectance": {"type": "rgb", "value": [0.1, 0.6, 0.2]},
         "highlight_reflectance": 0.3, "exponent": 40.0},
        {"diffuse_reflectance": 0.4, "highlight_reflectance": 0.1, "exponent": 12.0},
        {"diffuse_reflectance": 0.2, "specular_reflectance": 0.6},
        {"diffuse_reflectance": 0.3, "specular_reflectance": 0.5},
        {"diffuse_reflectance": 0.4, "highlight_reflectance": 0.1, "exponent": 12.0,
         "ambient": 0.1},
        {"diffuse_reflectance": {"type": "tachyon_wood", "scale": [0.05, 0.05, 0.05]}},
    ]
    bsdfs = [mi.load_dict({"type": "classic", **m}) for m in materials]
    spheres = {f"s{i}": {"type": "sphere", "radius": 0.3, "bsdf": bsdfs[m],
                         "center": [-0.66 + 0.66 * (i % 3), 0.66 - 0.66 * (i // 3), 0.0]}
               for i, m in enumerate((0, 1, 2, 0, 3, 4, 5, 6))}
    floor = {"type": "rectangle", "bsdf": bsdfs[2],
             "to_world": mi.ScalarTransform4f().translate([0, 0, -1]).scale(3)}
    light = {"type": "classic_light", "position": [1.0, 1.0, 3.0],
             "irradiance": {"type": "rgb", "value": 4.0}}
    return front_view(res, floor=floor, lamp=light, **spheres)


def _distinct_bsdfs(scene) -> int:
    return len({id(shape.bsdf()) for shape in scene.shapes()})


def test_shared_materials_render_the_same_image():
    """One BSDF per kind of constant material, its colours and numbers
    looked up per shape: the same image as one BSDF per material, from
    both integrators and in both styles."""
    from timebound import classic
    plain, shared = _six_materials(), _six_materials()
    assert classic.share_materials(shared) == 5      # 3 of one kind, 2 mirrors
    assert (_distinct_bsdfs(plain), _distinct_bsdfs(shared)) == (7, 4)
    assert classic.share_materials(shared) == 0      # nothing left to share
    for style in ("path", "whitted"):
        images = [np.array(timebound.render(s, spp=16, seed=2, style=style).image)
                  for s in (plain, shared)]
        assert images[0].max() > 0.05
        np.testing.assert_allclose(images[1], images[0], rtol=1e-4, atol=1e-6)
    path = mi.load_dict({"type": "path", "max_depth": 6})
    images = [np.array(mi.render(s, integrator=path, spp=16, seed=2)) for s in (plain, shared)]
    np.testing.assert_allclose(images[1], images[0], rtol=1e-4, atol=1e-6)


def test_a_shared_bsdfs_colours_are_its_parameters():
    """``mi.traverse`` lists one colour per material; changing one in place
    renders what that material with the new colour renders."""
    from timebound import classic
    scene = _six_materials()
    classic.share_materials(scene)
    params = mi.traverse(scene)
    key = next(k for k in params.keys() if k.endswith("diffuse_reflectance")
               and dr.width(params[k]) == 3)          # the kind with three materials
    colours = np.array(params[key])                  # channels x materials
    assert np.allclose(colours[:, 0], (0.7, 0.2, 0.1))
    colours[:, 0] = (0.1, 0.2, 0.7)
    params[key] = mi.Color3f(colours)
    params.update()
    def render(scene):
        return np.array(timebound.render(scene, spp=4, seed=1).image)
    edited = render(scene)
    expected = render(_six_materials(first=(0.1, 0.2, 0.7)))
    original = render(_six_materials())
    assert np.abs(expected - original).max() > 0.05
    np.testing.assert_allclose(edited, expected, rtol=1e-4, atol=1e-6)
