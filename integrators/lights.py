"""Which emitter a vertex samples: by shares measured on the scene, so that
the light the camera sees is least noisy.

Mitsuba's scene picks the emitter to sample by its ``sampling_weight``, by
default uniformly. Under two point lights of which one brings twice the
other's light, a uniform choice returns twice the one or twice the other,
where a choice in proportion returns the light of both every time; under a
sun and a constant sky, the BSDF's own samples find the sky, and the
emitter samples spent on it mostly duplicate them. Any choice that gives
every emitter a share converges to the same image.

The shares are measured once per scene (:func:`measured_shares`): camera
rays through a grid of the film; at each hit every emitter is sampled once,
its light times the BSDF towards the camera and its MIS weight, shadow ray
tested. Each emitter's share is then mixed with the scene's own (DEFENSIVE
of it), so that an emitter the probe could not see at work (lighting only
what is seen through a mirror, or the paths' later vertices) is still
sampled.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from .. import identity

#: The share of the scene's own choice kept in every emitter's.
DEFENSIVE = 0.1
#: Film positions probed, each way (fewer where the emitters are so many
#: that the probe would take more than MAX_PROBE_LANES lanes).
PROBE_GRID = 64
MAX_PROBE_LANES = 1 << 18
#: Rounds of the shares and the MIS weights that depend on them.
MIS_ROUNDS = 3
#: Shares within this factor of the scene's own are not worth a kernel of
#: their own: the scene's choice is kept.
MIN_CHANGE = 0.1

#: Measured choices, by scene key (:mod:`timebound.identity`): the
#: LightChoice, or None where the scene's own is kept.
_measured: dict = {}


class LightChoice:
    """Emitter sampling by given shares, as ``scene.sample_emitter_direction``
    and ``scene.pdf_emitter_direction`` do it by the scene's own."""

    def __init__(self, scene: mi.Scene, shares: np.ndarray):
        shares = np.asarray(shares, np.float64)
        self.shares = shares / shares.sum()
        self.count = len(shares)
        cdf = np.cumsum(self.shares)
        cdf[-1] = 1.0
        self.emitters = scene.emitters_dr()
        self.pmf = mi.Float(self.shares.astype(np.float32))
        self.cdf = mi.Float(cdf.astype(np.float32))
        # (an emitter hit names its emitter by Dr.Jit's instance ID)
        ids = np.array(dr.reinterpret_array(mi.UInt32, self.emitters), np.int64)
        by_id = np.zeros(int(ids.max()) + 1, np.float32)
        by_id[ids] = self.shares
        self.pmf_by_id = mi.Float(by_id)

    def frozen_arrays(self) -> tuple:
        """What the kernels that sample by these shares read."""
        return self.emitters, self.pmf, self.cdf, self.pmf_by_id

    def sample_direction(self, si, sample: mi.Point2f, active):
        """An emitter chosen by its share (``sample.x`` reused, as the
        scene does), a direction towards it, and its light over the pdf
        of both choices; shadow rays are the caller's."""
        x = sample.x
        index = dr.binary_search(0, self.count - 1,
                                 lambda i: dr.gather(mi.Float, self.cdf, i, active) <= x)
        pmf = dr.gather(mi.Float, self.pmf, index, active)
        below = dr.gather(mi.Float, self.cdf, index - 1, active & (index > 0))
        reused = dr.clip((x - below) / pmf, 0.0, dr.one_minus_epsilon(mi.Float))
        emitter = dr.gather(mi.EmitterPtr, self.emitters, index, active)
        ds, weight = emitter.sample_direction(si, mi.Point2f(reused, sample.y), active)
        ds.pdf *= pmf
        return ds, weight * dr.rcp(pmf)

    def pdf_direction(self, ref: mi.Interaction3f, ds: mi.DirectionSample3f, active):
        """The pdf with which :meth:`sample_direction` from ``ref`` gives
        ``ds`` (the direction to a point on ``ds.emitter``)."""
        pmf = dr.gather(mi.Float, self.pmf_by_id,
                        dr.reinterpret_array(mi.UInt32, ds.emitter), active)
        return ds.emitter.pdf_direction(ref, ds, active) * pmf


def choice_for(scene: mi.Scene, sensor: mi.Sensor, measure: bool = True) -> LightChoice | None:
    """Emitter sampling by measured shares for this scene, or None where
    the scene's own choice is as good (one emitter, or shares within
    MIN_CHANGE of its own) or, without ``measure``, nothing was measured
    yet. Measured once per scene and emitters (a few milliseconds, but the
    first in a process compiles a kernel); a scene edited since keeps its
    shares, which only costs noise: any shares converge to the same image."""
    if len(scene.emitters()) < 2:
        return None
    key = identity.scene_key(scene)
    if key not in _measured:
        if not measure:
            return None
        shares = measured_shares(scene, sensor)
        own = own_shares(scene)
        close = np.all(np.abs(shares - own) <= MIN_CHANGE * own)
        _measured[key] = None if close else LightChoice(scene, shares)
    return _measured[key]


def own_shares(scene: mi.Scene) -> np.ndarray:
    """The scene's own choice: each emitter by its ``sampling_weight``."""
    weights = np.array([e.sampling_weight() for e in scene.emitters()], np.float64)
    return weights / weights.sum()


def measured_shares(scene: mi.Scene, sensor: mi.Sensor, grid: int = PROBE_GRID,
                    seed: int = 0) -> np.ndarray:
    """Each emitter's share (see the module), mixed with the scene's own.

    Shares that minimise the summed relative variance of the probes'
    direct light, each probe's estimate weighed by one over its light
    squared plus 0.01 as relMSE weighs a pixel: each emitter's share in
    proportion to the root of its weighed second moment (a choice of one
    of several estimators, as in defensive importance sampling). What an
    emitter's sample brings is weighed by its MIS weight against the BSDF's
    sample, which depends on the shares: a few rounds find both (under a
    constant sky and a sun, the BSDF's samples find the sky, which the
    emitter's would mostly duplicate; on ``env-lit.xml`` at one sample a
    pixel, relMSE 0.15 with a uniform choice, 0.062 with the measured
    shares, the sky's 0.06: ``timebound bench lights``)."""
    own = own_shares(scene)
    grid = max(4, min(grid, math.isqrt(MAX_PROBE_LANES // len(own))))
    light, light_pdf, bsdf_pdf, delta = (a.reshape(len(own), -1)
                                         for a in _probe(scene, sensor, grid, seed))
    shares = own
    for _ in range(MIS_ROUNDS):
        em_pdf = shares[:, None] * light_pdf
        with np.errstate(invalid="ignore", divide="ignore"):
            mis = np.where(delta, 1.0, em_pdf ** 2 / (em_pdf ** 2 + bsdf_pdf ** 2))
        brought = light * np.nan_to_num(mis)
        per_probe = brought.sum(axis=0)
        moment = (brought ** 2 / (per_probe ** 2 + 0.01)).sum(axis=1)
        if not np.isfinite(moment).all() or moment.sum() <= 0.0:
            return own
        root = np.sqrt(moment)
        shares = (1.0 - DEFENSIVE) * root / root.sum() + DEFENSIVE * own
    return shares


def _probe(scene: mi.Scene, sensor: mi.Sensor, grid: int, seed: int) -> tuple:
    """Per emitter (major) and probe (minor): the luminance its sample
    brings (light over its direction's pdf, times the BSDF; 0 where
    blocked), that pdf, the BSDF's pdf of the direction, and whether the
    sample was of a delta emitter."""
    count = len(scene.emitters())
    lanes = count * grid * grid
    lane = dr.arange(mi.UInt32, lanes)
    which = lane // (grid * grid)
    cell = lane % (grid * grid)
    # (a stream per probe: each emitter is sampled at the same point)
    rng = mi.PCG32()
    rng.seed(mi.sample_tea_64(cell, dr.opaque(mi.UInt32, seed)), mi.UInt64(cell))
    film_pos = (mi.Point2f(mi.Float(cell % grid), mi.Float(cell // grid))
                + mi.Point2f(rng.next_float32(), rng.next_float32())) / grid
    ray, _ = sensor.sample_ray(sensor.shutter_open(), 0.0, film_pos, mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    hit = si.is_valid()
    emitter = dr.gather(mi.EmitterPtr, scene.emitters_dr(), which, hit)
    ds, light = emitter.sample_direction(si, mi.Point2f(rng.next_float32(), rng.next_float32()),
                                         hit)
    active = hit & (ds.pdf > 0.0)
    bsdf = si.bsdf(ray)
    value, bsdf_pdf = bsdf.eval_pdf(mi.BSDFContext(), si, si.to_local(ds.d), active)
    active &= ~scene.ray_test(si.spawn_ray_to(ds.p), active)
    brought = dr.select(active, mi.luminance(value * light), 0.0)
    brought = dr.select(dr.isfinite(brought), dr.maximum(brought, 0.0), 0.0)
    return (np.array(brought, np.float64), np.array(ds.pdf, np.float64),
            np.array(dr.select(active, bsdf_pdf, 0.0), np.float64), np.array(ds.delta, bool))


identity.on_release(lambda key: _measured.pop(key, None))
