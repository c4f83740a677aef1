"""One wave: every selected slot advances its path by one vertex.

This is the whole estimator, one bounce of Mitsuba's ``path`` integrator per
wave, written so that a wave is a pure function of (scene, records) that
returns the next records. Intersection, emission, light sampling, the shadow
test and BSDF sampling of one wave compile into one kernel. The wave knows
nothing of time.

Three stages, each a kernel over the lanes that need it (as in a wavefront
path tracer's stage queues): camera records are born over the lanes that
start a path, the bounce runs over every live lane, and finished paths are
splatted over the lanes that ended. The bounce, per lane, in order:
  1. a pending shadow ray (deferred mode) is tested; the light it carries,
     counted as if unoccluded until now, joins the path's radiance by the
     share that arrives (none where it is blocked);
  2. the path's ray is intersected; emitted light is added with Mitsuba's MIS
     weight; an emitter is sampled and a shadow ray carrying its unoccluded
     contribution ``c`` queued (deferred) or tested at once (immediate);
  3. the BSDF is sampled and Russian roulette applied as in ``path``;
  4. a path that ends here tests its last shadow ray now; its radiance is
     splatted with sample weight one and its slot becomes free (with
     ``split_delta``, unless a child waits in its branch slot: the path
     takes it up instead, :mod:`timebound.integrators.split`).

``style="whitted"`` changes steps 2 and 3: no MIS (the smooth lobes see light
only by emitter sampling), the BSDF sampled through its delta lobes only,
the classic BSDF's ambient term and the background added at hits and misses,
and shadow rays filtered by straight-through classic surfaces.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi

from .. import classic
from . import split
from .records import Records, record_type


@dataclass(frozen=True)
class WaveSettings:
    """Estimator options that change the compiled kernel."""

    max_depth: int = -1
    rr_depth: int = 5
    hide_emitters: bool = False
    deferred: bool = True
    #: Switches a scene analysis may turn off (timebound.analysis): whether a
    #: ray can hit an emitter, and whether sampling an emitter can ever help.
    hit_emitters: bool = True
    sample_emitters: bool = True
    #: ``style="whitted"``: light from the emitters at every hit, rays only
    #: through delta lobes (mirror, transmission, null), no smooth
    #: interreflection; and the classic BSDFs' flat ambient term at every
    #: hit, where any classic BSDF has one.
    whitted: bool = False
    ambient: bool = False
    #: What a ray that misses everything returns in the whitted style (RGB),
    #: or None.
    background: tuple | None = None
    #: Trace both the mirror and the transmitted child (integrators.split).
    split_delta: bool = False
    #: Shadow rays pass through straight-through classic surfaces, dimmed by
    #: their transmittance (Tachyon's filtered shadows; whitted style).
    filtered_shadows: bool = False
    #: End a path whose throughput falls below this (0: never; biased).
    cutoff: float = 0.0
    #: Whether a shadow ray can be blocked at all (analysis: ``no-occlusion``
    #: turns it off, and with it every shadow ray).
    occlusion: bool = True
    #: Whether light sampling needs its MIS weight (``no-light-mis``: only
    #: delta lights, whose weight is 1).
    light_mis: bool = True
    #: The scene's lobes (``no-mixed-lobes``): "smooth" (every lobe), "delta"
    #: (none smooth) or "mixed" (found per vertex from the flags).
    lobes: str = "mixed"
    #: Whether a ray can be refracted (``no-transmission``: the relative
    #: index of refraction stays 1).
    refraction: bool = True
    #: Records carry each camera sample's weight on the film (a policy that
    #: gives a pixel several samples in a pass: Policy.film_weight).
    film_weights: bool = False
    #: Deferred light joins the radiance at once and is subtracted when its
    #: shadow ray is blocked, instead of waiting apart (:func:`settle_shadow`);
    #: only for the accumulation study, which measures what it loses.
    take_back: bool = False

    @property
    def samples_lights(self) -> bool:
        """Whether a vertex may sample an emitter (no smooth lobe, none may)."""
        return self.sample_emitters and self.lobes != "delta"


def mis_weight(pdf_a, pdf_b):
    """Power heuristic, as in Mitsuba's ``path`` (0 where not finite)."""
    a2 = dr.square(pdf_a)
    b2 = dr.square(pdf_b)
    w = a2 / (a2 + b2)
    return dr.select(dr.isfinite(w), w, 0.0)


def max_depth_u32(max_depth: int) -> int:
    """Mitsuba stores max_depth=-1 as the largest unsigned value."""
    return 0xFFFFFFFF if max_depth < 0 else max_depth


class CameraSetup:
    """What a wave needs to turn (pixel, sample) into a camera ray."""

    def __init__(self, sensor: mi.Sensor, seed: int):
        film = sensor.film()
        self.sensor = sensor
        self.crop_size = mi.ScalarVector2u(film.crop_size())
        self.crop_offset = mi.ScalarVector2i(film.crop_offset())
        self.box_filter = film.rfilter().is_box_filter()
        self.needs_aperture = sensor.needs_aperture_sample()
        self.shutter_open = sensor.shutter_open()
        self.shutter_time = sensor.shutter_open_time()
        # Opaque, so that a new seed or resolution does not recompile.
        self.width = dr.opaque(mi.UInt32, int(self.crop_size[0]))
        self.seed = dr.opaque(mi.UInt32, int(seed) & 0xFFFFFFFF)

    def frozen_constants(self) -> tuple:
        """What :meth:`spawn` holds as constants (a frozen wave's key)."""
        return (id(self.sensor), type(self.sensor).__name__, tuple(self.crop_size),
                tuple(self.crop_offset), self.box_filter, self.needs_aperture,
                self.shutter_open, self.shutter_time)

    def frozen_arrays(self) -> tuple:
        """What :meth:`spawn` reads (a frozen wave's arrays)."""
        return self.sensor, self.width, self.seed

    def spawn(self, pixel: mi.UInt32, sample: mi.UInt32):
        """Camera ray, ray weight, splat position and RNG for each lane."""
        key_a = pixel ^ (self.seed * 0x9E3779B9)
        initstate = mi.sample_tea_64(key_a, sample, 4)
        initseq = mi.sample_tea_64(sample ^ self.seed, pixel, 4)
        rng = mi.PCG32()
        rng.seed(initstate, initseq)

        xy = mi.Point2f(mi.Point2u(pixel % self.width, pixel // self.width))
        xy += mi.Vector2f(self.crop_offset)
        sample_pos = xy + mi.Point2f(rng.next_float32(), rng.next_float32())
        # In its own pixel: a jitter within 2^-24 of one rounds the sum up to
        # the next pixel's edge in float32 (at x in 256..511 one sample in
        # 65K), whose statistics it would then join, and a pixel of one
        # sample would be left without any (for OIDN, a film with a hole).
        # The largest float below xy + 1 is one step down in its bits.
        edge = dr.reinterpret_array(mi.Point2f, dr.reinterpret_array(mi.Point2u, xy + 1.0) - 1)
        sample_pos = dr.minimum(sample_pos, edge)
        scale = 1.0 / mi.ScalarVector2f(self.crop_size)
        offset = -mi.ScalarVector2f(self.crop_offset) * scale
        adjusted = dr.fma(sample_pos, scale, offset)
        aperture = mi.Point2f(0.5)
        if self.needs_aperture:
            aperture = mi.Point2f(rng.next_float32(), rng.next_float32())
        time = mi.Float(self.shutter_open)
        if self.shutter_time > 0:
            time += rng.next_float32() * self.shutter_time
        ray, ray_weight = self.sensor.sample_ray(time, 0.0, adjusted, aperture)
        splat_pos = mi.Point2f(xy if self.box_filter else sample_pos)
        return ray, mi.Color3f(ray_weight), splat_pos, rng


def spawn_camera_records(scene: mi.Scene, camera: CameraSetup, pixel: mi.UInt32,
                         sample: mi.UInt32, rank: mi.UInt32,
                         settings: WaveSettings, film_weight=None) -> Records:
    """Camera records for these (pixel, sample) pairs: the first stage of a
    path, run only over the lanes that start one. ``film_weight``: each
    sample's weight on the film, where ``settings.film_weights``."""
    ray, ray_weight, pos, rng = camera.spawn(pixel, sample)
    n = dr.width(rank)
    has_env = scene.environment() is not None
    optional = {}
    if settings.split_delta:
        optional = dict(b_o=dr.zeros(mi.Point3f, n), b_d=dr.zeros(mi.Vector3f, n),
                        b_beta=dr.zeros(mi.Color3f, n), b_eta=dr.full(mi.Float, 1.0, n),
                        b_depth=dr.zeros(mi.UInt32, n), b_pending=dr.zeros(mi.Bool, n))
    if settings.film_weights:
        optional["film_weight"] = mi.Float(film_weight)
    return record_type(settings.split_delta, settings.film_weights)(
        o=ray.o, d=ray.d, beta=ray_weight, L=dr.zeros(mi.Color3f, n),
        eta=dr.full(mi.Float, 1.0, n), depth=dr.zeros(mi.UInt32, n), pos=pos, rank=rank,
        prev_p=dr.zeros(mi.Point3f, n), prev_pdf=dr.full(mi.Float, 1.0, n),
        prev_delta=dr.full(mi.Bool, True, n),
        valid=dr.full(mi.Bool, (not settings.hide_emitters) and has_env, n),
        rng_state=rng.state, rng_inc=rng.inc, alive=dr.full(mi.Bool, True, n),
        s_o=dr.zeros(mi.Point3f, n), s_d=dr.zeros(mi.Vector3f, n),
        s_tmax=dr.zeros(mi.Float, n), s_c=dr.zeros(mi.Color3f, n),
        s_pending=dr.zeros(mi.Bool, n), **optional)


def splat_paths(block: mi.ImageBlock, rec: Records, active=True, stats=None) -> None:
    """Add the radiance of these paths to the film, at their film weight
    (one unless the records carry one; alpha from whether the path hit
    anything, as in Mitsuba's ``path``), and to the per-pixel moments,
    unweighted, when ``stats`` (a PixelStats) is given."""
    L = dr.select(rec.valid, rec.L, 0.0)
    alpha = dr.select(rec.valid, 1.0, 0.0)
    weight = getattr(rec, "film_weight", None)
    if weight is None:
        block.put(rec.pos, mi.Color0f(), L, alpha, 1.0, active)
    else:
        # The film divides by the summed weight: value and alpha come weighted.
        block.put(rec.pos, mi.Color0f(), L * weight, alpha * weight, weight, active)
    if stats is not None:
        stats.add_samples(rec.pos, L, active)


def run_wave(scene: mi.Scene, rec: Records, settings: WaveSettings, stats=None, lights=None):
    """Advance every lane's path by one vertex. Returns the next records,
    per-lane counts (shadow rays traced, paths ended for a non-finite
    throughput, paths whose non-finite radiance was dropped, paths ended by
    the ``cutoff``) and whether the
    path ended (its radiance is then final, to be splatted). ``stats`` (a
    PixelStats), when given, receives the features of camera rays' hits.
    ``lights`` (a :class:`~timebound.integrators.lights.LightChoice`), when
    given, chooses the emitter each vertex samples; else the scene does."""
    max_depth = max_depth_u32(settings.max_depth)
    o, d, beta, eta, depth = rec.o, rec.d, mi.Color3f(rec.beta), rec.eta, rec.depth
    L = type(rec.L)(rec.L)  # Color3f; Color3d in the accumulation study
    pos, rank, prev_p, prev_pdf, prev_delta = rec.pos, rec.rank, rec.prev_p, rec.prev_pdf, rec.prev_delta
    valid = mi.Bool(rec.valid)
    rng = mi.PCG32()
    rng.state, rng.inc = rec.rng_state, rec.rng_inc
    alive = rec.alive
    pending = rec.s_pending

    # ---- 1. Deferred shadow ray of the previous vertex --------------------
    if settings.deferred and settings.samples_lights and settings.occlusion:
        L = settle_shadow(scene, rec, L, settings)
    shadows = mi.UInt32(pending)

    # ---- 2. Intersect, emission ------------------------------------------
    ray = mi.Ray3f(o, d)
    # Camera rays as coherent as in Mitsuba's ``path``: the hint changes how
    # Embree breaks ties between coplanar surfaces, so ``path`` sees the same.
    si = scene.ray_intersect(ray, mi.RayFlags.All, depth == 0, alive)
    if settings.hide_emitters:
        # Camera rays pass through area emitters (Mitsuba's skip_area_emitters).
        skip = alive & (depth == 0) & si.is_valid() & (si.emitter(scene) != None)  # noqa: E711
    else:
        skip = mi.Bool(False)
    shade = alive & ~skip

    if settings.hit_emitters:
        prev_si = dr.zeros(mi.Interaction3f)
        prev_si.p = prev_p
        ds = mi.DirectionSample3f(scene, si, prev_si)
        emitted = ds.emitter.eval(si, shade & (prev_pdf > 0))
        if settings.lobes == "delta":
            # Every vertex so far was a delta bounce (or the camera), which
            # light sampling cannot reach: the MIS weight is 1.
            L[shade] = dr.fma(beta, emitted, L)
        else:
            # With smooth lobes only, the camera ray is the one delta vertex.
            came_by_delta = (depth == 0) if settings.lobes == "smooth" else prev_delta
            em_pdf = (scene.pdf_emitter_direction(prev_si, ds, shade & ~came_by_delta)
                      if lights is None else
                      lights.pdf_direction(prev_si, ds, shade & ~came_by_delta))
            em_pdf = dr.select(came_by_delta, 0.0, em_pdf)
            L[shade] = dr.fma(beta, emitted * mis_weight(prev_pdf, em_pdf), L)

    if settings.background is not None:
        missed = shade & ~si.is_valid()
        L[missed] = dr.fma(beta, mi.Color3f(settings.background), L)
        valid |= missed

    active_next = shade & (depth + 1 < max_depth) & si.is_valid()
    if settings.hit_emitters and not settings.hide_emitters:
        valid |= shade & ~active_next & (si.emitter(scene) != None)  # noqa: E711

    # ---- Emitter sampling -------------------------------------------------
    ctx = mi.BSDFContext()
    bsdf = si.bsdf(ray)
    if settings.ambient:
        hit = shade & si.is_valid()
        L[hit] = dr.fma(beta, classic.ambient(bsdf, si, hit), L)
    if stats is not None:
        stats.add_primary(pos, si, bsdf, alive & (depth == 0) & ~skip)
    em_sample = mi.Point2f(rng.next_float32(), rng.next_float32())  # drawn either way
    if settings.samples_lights:
        active_em = mi.Bool(active_next)
        if settings.lobes == "mixed":
            active_em &= mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        if lights is None:
            ds_em, em_weight = scene.sample_emitter_direction(si, em_sample, False, active_em)
        else:
            ds_em, em_weight = lights.sample_direction(si, em_sample, active_em)
        active_em &= ds_em.pdf != 0.0
        wo = si.to_local(ds_em.d)
    else:
        active_em = mi.Bool(False)
        wo = mi.Vector3f(0, 0, 1)

    sample_1 = rng.next_float32()
    sample_2 = mi.Point2f(rng.next_float32(), rng.next_float32())
    if settings.split_delta:
        q = split.smooth_share(bsdf, settings.whitted)
        if settings.whitted:
            bsdf_val, bsdf_pdf = bsdf.eval_pdf(ctx, si, wo, active_em)
        else:
            bsdf_val, bsdf_pdf = split.mis_pdf(bsdf, si, wo, q, active_em)
        children = split.sample_children(bsdf, si, rng.next_float32(), sample_1, sample_2, q,
                                         ~rec.b_pending, active_next)
        bs, bsdf_weight = children.bs, children.weight
    elif settings.whitted:
        # Smooth lobes see light only by emitter sampling (no MIS: nothing
        # else samples them); the path goes on through the delta lobes.
        bsdf_val, bsdf_pdf = bsdf.eval_pdf(ctx, si, wo, active_em)
        delta_ctx = mi.BSDFContext()
        delta_ctx.type_mask = +mi.BSDFFlags.Delta
        bs, bsdf_weight = bsdf.sample(delta_ctx, si, sample_1, sample_2, active_next)
    else:
        bsdf_val, bsdf_pdf, bs, bsdf_weight = bsdf.eval_pdf_sample(
            ctx, si, wo, sample_1, sample_2, active_next)
    if settings.samples_lights:
        if settings.whitted or not settings.light_mis:
            mis_em = mi.Float(1.0)
        else:
            mis_em = dr.select(ds_em.delta, 1.0, mis_weight(ds_em.pdf, bsdf_pdf))
        c = dr.select(active_em, beta * bsdf_val * em_weight * mis_em, 0.0)
        shadow_ray = si.spawn_ray_to(ds_em.p)

    # ---- 3. BSDF sampling, Russian roulette -------------------------------
    next_ray = si.spawn_ray(si.to_world(bs.wo))
    beta_next = beta * bsdf_weight
    eta_next = eta * bs.eta if settings.refraction else eta
    if settings.lobes == "smooth":
        valid |= shade & si.is_valid()
    else:
        valid |= shade & si.is_valid() & ~mi.has_flag(bs.sampled_type, mi.BSDFFlags.Null)
    depth_next = dr.select(shade & si.is_valid(), depth + 1, depth)
    throughput_max = dr.max(beta_next)
    if settings.refraction:
        rr_prob = dr.minimum(throughput_max * dr.square(eta_next), 0.95)
    else:
        rr_prob = dr.minimum(throughput_max, 0.95)
    rr_active = depth_next >= settings.rr_depth
    rr_continue = rng.next_float32() < rr_prob
    beta_next[rr_active] = beta_next * dr.rcp(rr_prob)
    continues = active_next & (~rr_active | rr_continue) & (throughput_max != 0.0)
    # Guard: a throughput that is NaN or infinite (a degenerate BSDF sample)
    # ends the path here rather than poisoning the film; counted.
    broken = continues & ~dr.isfinite(throughput_max)
    continues &= ~broken
    if settings.cutoff > 0.0:
        # An approximation the user asked for: weak paths end (counted).
        weak = continues & (throughput_max < settings.cutoff)
        continues &= ~weak

    # ---- 2b/4. Shadow ray now or later ------------------------------------
    if settings.samples_lights:
        defer = settings.deferred and settings.occlusion
        test_now = active_em & (~continues if defer else mi.Bool(True))
        # The light that joins L now: what a shadow ray tested now lets
        # through; a pending one's light waits in ``s_c`` (or, with
        # ``take_back``, joins at once and is subtracted if blocked).
        joins = active_em if settings.take_back else test_now
        if not settings.occlusion:
            L[active_em] = L + c       # nothing can block it: no ray traced
        elif settings.filtered_shadows:
            seen = dr.select(test_now, filtered_visibility(scene, shadow_ray, test_now), 1.0)
            L[joins] = dr.fma(c, seen, L)
        else:
            occluded = scene.ray_test(shadow_ray, test_now)
            L[joins & ~occluded] = L + c
        if settings.occlusion:
            shadows += mi.UInt32(test_now)
        new_pending = active_em & ~test_now

    finished = alive & ~(continues | skip)
    if settings.split_delta:
        # Push the waiting child; a path that ends takes up its branch.
        push = children.push & continues
        branch_d = si.to_world(children.branch_wo)
        branch_beta = beta * children.branch_weight
        push &= dr.isfinite(dr.max(branch_beta))
        b_o = dr.select(push, si.spawn_ray(branch_d).o, rec.b_o)
        b_d = dr.select(push, branch_d, rec.b_d)
        b_beta = dr.select(push, branch_beta, rec.b_beta)
        b_eta = dr.select(push, eta * children.branch_eta, rec.b_eta)
        b_depth = dr.select(push, depth_next, rec.b_depth)
        popped = finished & rec.b_pending
        b_pending = (rec.b_pending | push) & ~popped
        finished &= ~popped
    # Guard: radiance that is NaN or infinite is dropped with its path; counted.
    spoiled = alive & ~dr.isfinite(dr.max(L))
    L[spoiled] = 0.0
    counts = mi.Vector4u(shadows, mi.UInt32(broken), mi.UInt32(spoiled),
                         mi.UInt32(weak) if settings.cutoff > 0.0 else 0)

    # ---- Next records -------------------------------------------------------
    out = record_type(settings.split_delta, settings.film_weights)(
        o=dr.select(skip, si.spawn_ray(d).o, next_ray.o),
        d=dr.select(skip, d, next_ray.d),
        beta=dr.select(skip, beta, beta_next),
        L=L,
        eta=dr.select(skip, eta, eta_next) if settings.refraction else eta,
        depth=depth_next,
        pos=pos,
        rank=rank,
        prev_p=dr.select(skip, prev_p, si.p),
        prev_pdf=dr.select(skip, prev_pdf, bs.pdf),
        # Known from the scene where its lobes are all of one kind: passed
        # through untouched, neither read nor written.
        prev_delta=(prev_delta if settings.lobes != "mixed" else dr.select(
            skip, prev_delta, mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta))),
        valid=valid,
        rng_state=rng.state,
        rng_inc=rng.inc,
        alive=continues | skip,
        s_o=rec.s_o, s_d=rec.s_d, s_tmax=rec.s_tmax, s_c=rec.s_c, s_pending=rec.s_pending,
        **({"film_weight": rec.film_weight} if settings.film_weights else {}),
    )
    if settings.deferred and settings.samples_lights:
        out.s_o, out.s_d, out.s_tmax = shadow_ray.o, shadow_ray.d, shadow_ray.maxt
        out.s_c, out.s_pending = c, new_pending
    # Otherwise nothing is ever pending: the shadow fields pass through
    # untouched, so that a wave in place neither reads nor writes them.
    if settings.split_delta:
        # A delta child: its MIS state is that of a delta bounce.
        out.o, out.d = dr.select(popped, b_o, out.o), dr.select(popped, b_d, out.d)
        out.beta = dr.select(popped, b_beta, out.beta)
        out.eta = dr.select(popped, b_eta, out.eta)
        out.depth = dr.select(popped, b_depth, out.depth)
        out.prev_p = dr.select(popped, b_o, out.prev_p)
        out.prev_pdf = dr.select(popped, 1.0, out.prev_pdf)
        out.prev_delta = out.prev_delta | popped
        out.alive = out.alive | popped
        out.b_o, out.b_d, out.b_beta, out.b_eta = b_o, b_d, b_beta, b_eta
        out.b_depth, out.b_pending = b_depth, b_pending
    return out, counts, finished


def trace_paths(scene: mi.Scene, rec: Records, settings: WaveSettings, stats=None,
                lights=None):
    """Trace every lane's path to its end in one kernel: the bounce of
    :func:`run_wave` inside a symbolic loop, shadow rays tested at once
    (inside one kernel there is no later wave to defer them to). Returns the
    final records and, per lane, the bounce rays traced and the counts of
    :func:`run_wave` summed over the path (``stats``, ``lights``: as
    there)."""
    immediate = dataclasses.replace(settings, deferred=False)
    n = dr.width(rec.alive)
    bounces, counts = dr.zeros(mi.UInt32, n), dr.zeros(mi.Vector4u, n)

    def body(rec, bounces, counts):
        bounces += mi.UInt32(rec.alive)
        rec, wave_counts, _ = run_wave(scene, rec, immediate, stats, lights)
        return rec, bounces, counts + wave_counts

    # Recorded once: with OptimizeLoops Dr.Jit records the body twice (to
    # find the state that does not change), which doubles the Python side of
    # every wave (1.3 ms of 9 on a Tachyon scene) and gains nothing here.
    # (Without it, state that stays a literal, such as the radiance in a
    # scene that cannot light a path, needs no copy in memory either: such
    # a copy, of a wave's width, would be a kernel that a frozen wave
    # replays at the width it was recorded at.)
    with dr.scoped_set_flag(dr.JitFlag.OptimizeLoops, False):
        rec, bounces, counts = dr.while_loop((rec, bounces, counts),
                                             lambda rec, b, c: rec.alive, body,
                                             label="timebound.trace_paths")
    return rec, bounces, counts


def run_shadow_wave(scene: mi.Scene, rec: Records, settings: WaveSettings):
    """Trace only the pending shadow rays of these records, adding the
    light of those that arrive. Used to settle deferred shadows when no
    further bounce will come (the deadline), at a fraction of a wave's cost.
    Returns (L, s_pending) for the lanes."""
    return settle_shadow(scene, rec, rec.L, settings), dr.zeros(mi.Bool, dr.width(rec.s_pending))


def settle_shadow(scene: mi.Scene, rec: Records, L, settings: WaveSettings):
    """``L`` once each lane's pending shadow ray is traced: its light
    (``s_c``, counted as if unoccluded until now) joins ``L`` by the share
    that arrives. Kept apart until then, rather than added at once and
    subtracted where blocked: beside a light 1e9 times brighter, that
    subtraction rounds away the low bits of ``L`` (the accumulation study in
    BENCHMARKS.md). ``take_back`` is that scheme, kept for the study."""
    pending = rec.s_pending
    s_ray = mi.Ray3f(rec.s_o, rec.s_d, rec.s_tmax, 0.0, mi.Color0f())
    if settings.filtered_shadows:
        seen = filtered_visibility(scene, s_ray, pending)
    else:
        seen = dr.select(scene.ray_test(s_ray, pending), 0.0, 1.0)
    if settings.take_back:
        return dr.select(pending, L - rec.s_c * (1.0 - seen), L)
    return dr.select(pending, dr.fma(rec.s_c, seen, L), L)


#: Transparent surfaces a filtered shadow ray passes at most; a ray that
#: meets more is taken as blocked.
MAX_FILTER_SURFACES = 16


def filtered_visibility(scene: mi.Scene, ray: mi.Ray3f, active) -> mi.Color3f:
    """The share of a shadow ray's light that arrives: the product of the
    straight-through transmittances of the classic surfaces it crosses, 0 at
    any other surface (Tachyon's filtered shadows)."""
    n = dr.width(active)
    seen = dr.full(mi.Color3f, 1.0, n)
    end = ray.o + ray.d * ray.maxt
    count = dr.zeros(mi.UInt32, n)

    def body(ray, seen, active, count):
        si = scene.ray_intersect(ray, mi.RayFlags.All, False, active)
        hit = active & si.is_valid()
        seen[hit] = seen * classic.straight_transmittance(si.bsdf(ray), si, hit)
        count += mi.UInt32(hit)
        seen[hit & (count >= MAX_FILTER_SURFACES)] = 0.0
        active = hit & (dr.max(seen) > 0.0)
        ray = dr.select(active, si.spawn_ray_to(end), ray)
        return ray, seen, active, count

    _, seen, _, _ = dr.while_loop((mi.Ray3f(ray), seen, mi.Bool(active), count),
                                  lambda ray, seen, active, count: active, body,
                                  label="timebound.filtered_shadow")
    return seen
