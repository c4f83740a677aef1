"""``split_delta``: at a hit, trace both the mirror and the transmitted child
(Whitted's two rays) instead of choosing one of them at random.

A record has room for one pending branch (the ``b_*`` fields of
:class:`SplitRecords`): the path goes on with the mirror child while the
transmitted one waits, and takes it up when the path ends, adding to the
same radiance. Where the room is taken (a split further down the same
path), the two children are chosen between at random, as without splitting.

Each child comes from the BSDF sampled with a context that allows only its
lobes (smooth; delta reflection; delta transmission and null), so that it
carries its lobe's full weight, whatever the BSDF. In the path style the
smooth child and the delta children are chosen between first: the smooth
one with probability ``q = 1/2`` where the BSDF has both kinds (1 or 0
where it has one), so that the MIS pdf of the smooth child is ``q`` times
its own pdf. All the probabilities are the estimator's own, so it stays
unbiased: it converges to what ``path`` (or ``style="whitted"``) converges to.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi


@dataclass
class Children:
    """The continuing child, and the branch to push (where ``push``)."""

    bs: mi.BSDFSample3f
    weight: mi.Color3f
    push: mi.Bool
    branch_wo: mi.Vector3f
    branch_weight: mi.Color3f
    branch_eta: mi.Float


def _masked(flags) -> mi.BSDFContext:
    ctx = mi.BSDFContext()
    ctx.type_mask = +flags
    return ctx


def smooth_share(bsdf: mi.BSDFPtr, whitted: bool) -> mi.Float:
    """``q``: how often the smooth child is chosen over the delta ones."""
    if whitted:
        return mi.Float(0.0)
    flags = bsdf.flags()
    smooth = mi.has_flag(flags, mi.BSDFFlags.Smooth)
    delta = mi.has_flag(flags, mi.BSDFFlags.Delta)
    return dr.select(smooth, dr.select(delta, 0.5, 1.0), 0.0)


def mis_pdf(bsdf, si, wo, q, active):
    """(f*cos, pdf) of the smooth lobes for an emitter sample, the pdf being
    the split sampler's (``q`` times the smooth lobes' own)."""
    value, pdf = bsdf.eval_pdf(_masked(mi.BSDFFlags.Smooth), si, wo, active)
    return value, q * pdf


def sample_children(bsdf, si, s_class, s1, s2, q, slot_free, active) -> Children:
    """The children of a hit: the smooth one with probability ``q``, else the
    delta ones, both where the branch slot is free."""
    bs_s, w_s = bsdf.sample(_masked(mi.BSDFFlags.Smooth), si, s1, s2, active)
    bs_m, w_m = bsdf.sample(_masked(mi.BSDFFlags.DeltaReflection), si, s1, s2, active)
    bs_t, w_t = bsdf.sample(_masked(mi.BSDFFlags.DeltaTransmission | mi.BSDFFlags.Null),
                            si, s1, s2, active)
    n_m, n_t = dr.max(w_m), dr.max(w_t)
    has_m, has_t = n_m > 0.0, n_t > 0.0

    choose_smooth = s_class < q
    delta_share = 1.0 - q
    both = ~choose_smooth & has_m & has_t
    push = both & slot_free
    # Without room for the branch, one of the two at random, by weight.
    u = dr.select(delta_share > 0.0, (s_class - q) / delta_share, 0.0)
    r = dr.select(has_m & has_t, n_m / (n_m + n_t), dr.select(has_m, 1.0, 0.0))
    take_mirror = ~choose_smooth & (push | (u < r))

    bs = dr.select(choose_smooth, bs_s, dr.select(take_mirror, bs_m, bs_t))
    weight = dr.select(choose_smooth, w_s / dr.maximum(q, 1e-30), 0.0)
    mirror_prob = dr.select(push, 1.0, r) * delta_share
    weight = dr.select(take_mirror, w_m / dr.maximum(mirror_prob, 1e-30), weight)
    trans_prob = (1.0 - r) * delta_share
    weight = dr.select(~choose_smooth & ~take_mirror, w_t / dr.maximum(trans_prob, 1e-30),
                       weight)
    # The smooth child's pdf for MIS at an emitter it hits: q times its own.
    bs.pdf = dr.select(choose_smooth, q * bs_s.pdf, bs.pdf)
    return Children(bs=bs, weight=dr.select(active, weight, 0.0), push=active & push,
                    branch_wo=bs_t.wo, branch_weight=w_t / dr.maximum(delta_share, 1e-30),
                    branch_eta=bs_t.eta)
