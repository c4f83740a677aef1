"""Policies: the order of work.

A policy answers two questions, and nothing else:

* which camera sample comes next: ``camera_sample(rank)`` maps the rank of a
  camera sample (0, 1, 2, ... in the order they are born) to a pixel and the
  index of the sample within that pixel;
* which records go into the next wave when not all of them fit:
  ``priority(records)`` gives each pool record a key (higher goes first) and
  ``camera_priority(rank)`` the key of a camera sample not yet born. Camera
  keys must not increase with rank: the scheduler takes unborn camera
  samples in rank order.

A policy knows the pool's fields (:class:`timebound.integrators.Records`) and
nothing of kernels, time or the film. Write a new one by subclassing
:class:`Policy` and overriding any of the three methods.
"""

from __future__ import annotations

import functools

import drjit as dr
import mitsuba as mi
import numpy as np


class Policy:
    """Base policy: pass-major camera order (sample 0 of every pixel, then
    sample 1, ...) in raster order, and every record equally urgent."""

    name = "policy"
    #: True: each wave traces its camera samples to the end of their paths in
    #: one kernel, and ``priority`` is never asked (there is nothing to order).
    whole_paths = False

    def prepare(self, width: int, height: int, spp: int, seed: int) -> None:
        """Called once per render before the first wave."""
        self.width, self.height, self.spp, self.seed = width, height, spp, seed
        self.pixel_count = width * height
        self._spp = dr.opaque(mi.UInt32, spp)
        self._pixels = dr.opaque(mi.UInt32, self.pixel_count)
        order = self.pixel_order()
        # A copy in Dr.Jit's memory: converting a numpy array maps its memory.
        self._order = None if order is None else \
            dr.copy(mi.UInt32(np.ascontiguousarray(order, np.uint32)))

    def pixel_order(self) -> np.ndarray | None:
        """Pixel indices in the order they are visited (``None``: raster)."""
        return None

    def _pixel_at(self, i: mi.UInt32) -> mi.UInt32:
        return i if self._order is None else dr.gather(mi.UInt32, self._order, i)

    def camera_sample(self, rank: mi.UInt32):
        """(pixel index, sample index) of the camera sample of this rank."""
        return self._pixel_at(rank % self._pixels), rank // self._pixels

    def camera_priority(self, rank: np.ndarray) -> np.ndarray:
        return np.zeros(len(rank), np.float32)

    def priority(self, records) -> mi.Float:
        return dr.zeros(mi.Float, dr.width(records.alive))

    def __repr__(self):
        return f"{type(self).__name__}()"


class PixelMajor(Policy):
    """Each pixel's samples one after another; older camera samples first, so
    that a pixel's ray tree finishes before later pixels take the waves."""

    def camera_sample(self, rank):
        return self._pixel_at(rank // self._spp), rank % self._spp

    def camera_priority(self, rank):
        return -rank.astype(np.float64)

    def priority(self, records):
        return -mi.Float(records.rank)


class ScanlinePolicy(PixelMajor):
    """Tachyon's order: pixel after pixel in raster order, each traced to the
    end of its ray tree. Under a deadline the bottom of the image stays empty."""

    name = "scanline"


class RandomPolicy(PixelMajor):
    """Pixels in a random order (seeded), each traced to the end: under a
    deadline the whole image is covered evenly, if sparsely."""

    name = "random"

    def pixel_order(self):
        return random_permutation(self.pixel_count, self.seed)


@functools.lru_cache(maxsize=8)
def random_permutation(count: int, seed: int) -> np.ndarray:
    """A seeded random order of ``count`` pixels (cached: computing one for a
    large image takes longer than a short budget can spare)."""
    order = np.random.default_rng(seed).permutation(count).astype(np.uint32)
    order.flags.writeable = False
    return order


@functools.lru_cache(maxsize=8)
def scrambled_zorder(width: int, height: int, seed: int) -> np.ndarray:
    """A low-discrepancy pixel order: the Morton (Z-order) index read from its
    coarsest digit up, each digit scrambled by a hash of the digits above it
    (nested scrambling). Any prefix of the order is spread over the image:
    the first four pixels fall in four quadrants, the first sixteen in
    sixteen cells, and so on."""
    levels = max(1, int(np.ceil(np.log2(max(width, height, 2)))))
    y, x = np.divmod(np.arange(width * height, dtype=np.uint64), np.uint64(width))
    key = np.zeros_like(x)
    prefix = np.zeros_like(x)
    salt = np.uint64((seed * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019) & 0xFFFFFFFFFFFFFFFF)
    for level in range(levels):
        shift = np.uint64(levels - 1 - level)
        digit = ((x >> shift) & np.uint64(1)) | (((y >> shift) & np.uint64(1)) << np.uint64(1))
        h = (prefix * np.uint64(0xBF58476D1CE4E5B9) + salt + np.uint64(level)) & np.uint64(0xFFFFFFFFFFFFFFFF)
        h ^= h >> np.uint64(31)
        h = (h * np.uint64(0x94D049BB133111EB)) & np.uint64(0xFFFFFFFFFFFFFFFF)
        h ^= h >> np.uint64(29)
        key |= (digit ^ (h & np.uint64(3))) << np.uint64(2 * level)
        prefix = (prefix << np.uint64(2)) | digit
    order = np.argsort(key, kind="stable").astype(np.uint32)
    order.flags.writeable = False  # cached: shared by every render of this size
    return order


#: Ranks per block of the Z-order that are taken in pixel order (see below).
COHERENT_BLOCK = 8192
#: The first camera samples of a render, taken in the spread order exactly.
SPREAD_PREFIX = 4096


@functools.lru_cache(maxsize=8)
def coherent_zorder(width: int, height: int, seed: int, block: int = COHERENT_BLOCK):
    """The scrambled Z-order with each run of ``block`` ranks sorted by pixel
    index. A wave of whole blocks covers exactly the pixels the Z-order would
    (spread over the image), but its neighbouring lanes now hold nearby
    pixels, whose rays traverse the same nodes and splat into the same
    memory: incoherent lanes cost about a third more."""
    order = scrambled_zorder(width, height, seed).copy()
    for start in range(0, len(order), block):
        order[start:start + block].sort()
    order.flags.writeable = False
    return order


class ZOrderPolicy(Policy):
    """Pass-major in a scrambled, bit-reversed Z-order: every pass covers the
    image evenly, so any stopping point leaves an even spread of samples.
    The first SPREAD_PREFIX samples take pixels in that order exactly (any
    prefix of them is spread over the image, which matters when a tiny budget
    cuts them); the rest take each block of it in pixel order, for coherent
    lanes (a wave of whole blocks covers the same pixels)."""

    name = "zorder"

    #: The scrambling of the order: fixed, so that the tables are computed
    #: once per image size (the seed of a render changes its samples, not
    #: this order; computing it takes longer than a short budget can spare).
    scramble = 0

    def pixel_order(self):
        return scrambled_zorder(self.width, self.height, self.scramble)

    def prepare(self, width, height, spp, seed):
        super().prepare(width, height, spp, seed)
        self._coherent = dr.copy(mi.UInt32(coherent_zorder(width, height, self.scramble)))

    def camera_sample(self, rank):
        index, sample = rank % self._pixels, rank // self._pixels
        spread = dr.gather(mi.UInt32, self._order, index)
        coherent = dr.gather(mi.UInt32, self._coherent, index)
        return dr.select(rank < dr.opaque(mi.UInt32, SPREAD_PREFIX), spread, coherent), sample


class WeightPolicy(ZOrderPolicy):
    """Highest weight first, as in the priority-queue ray tracer: a camera
    record weighs 1/(samples planned for its pixel) and a child inherits its
    parent's weight times the BSDF weight. So all first hits of a pass go
    before any bounce, and bright specular chains before dim diffuse ones."""

    name = "weight"

    def camera_priority(self, rank):
        return np.full(len(rank), 1.0 / self.spp, np.float32)

    def priority(self, records):
        return dr.max(records.beta) / mi.Float(self._spp)


class PathsPolicy(ZOrderPolicy):
    """Whole paths, pass after pass in the scrambled Z-order: each wave takes
    the next camera samples and traces them to the end in one kernel, as
    Mitsuba's megakernel does, so a sample costs one launch rather than one
    per bounce and nothing is left in flight at the deadline. Rays are not
    ordered by weight within a path; the deadline decides how many samples
    each wave takes."""

    name = "paths"
    whole_paths = True


BUILTIN_POLICIES = {cls.name: cls for cls in
                    (WeightPolicy, PathsPolicy, ScanlinePolicy, RandomPolicy, ZOrderPolicy)}


def resolve_policy(policy) -> Policy:
    """A Policy instance from a built-in name, a Policy subclass or instance."""
    if isinstance(policy, Policy):
        return policy
    if isinstance(policy, type) and issubclass(policy, Policy):
        return policy()
    if isinstance(policy, str) and policy in BUILTIN_POLICIES:
        return BUILTIN_POLICIES[policy]()
    raise ValueError(f"policy: expected one of {', '.join(BUILTIN_POLICIES)} or a "
                     f"timebound.Policy, got {policy!r}")
