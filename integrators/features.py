"""Per-pixel sums that reconstruction reads: what the camera rays hit, and
how much the samples of each pixel disagree.

Recorded inside the wave kernels as a few scatter-adds per camera sample, so
that they cost almost nothing next to the paths that produce them:
* at a camera ray's hit (its first vertex): the albedo (diffuse reflectance;
  one where a surface reflects no diffuse light or the ray missed, so that
  dividing by it keeps the colour), the shading normal and the distance;
* when a path's radiance is final (the splat): the radiance and its
  luminance squared, from which the variance of each pixel's mean follows.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

#: Channels of the primary-hit sums: albedo RGB, normal XYZ, distance, count.
PRIMARY_CHANNELS = 8
#: Channels of the sample moments: radiance RGB, luminance squared, count.
MOMENT_CHANNELS = 5
#: Weights of ``mi.luminance`` (linear sRGB to Y), for numpy.
LUMINANCE = np.array([0.212671, 0.715160, 0.072169], np.float32)


class PixelStats:
    """Sums per pixel, in flat Dr.Jit arrays (pixel-major, channel-minor).

    The moments are box-filtered (each sample counts in the pixel it falls
    in) whatever the film's reconstruction filter: their mean is a noisy
    image whose noise is independent from pixel to pixel, which is what a
    denoiser expects, and their spread is the variance of that mean.

    ``primary=False`` keeps the moments only (a policy's statistics): the
    primary-hit features cost a BSDF evaluation and eight atomic adds per
    camera ray, a quarter of a render's throughput."""

    def __init__(self, width: int, height: int, crop_offset, primary: bool = True):
        self.width, self.height = int(width), int(height)
        n = self.width * self.height
        self.records_primary = primary
        self.primary = dr.zeros(mi.Float, n * PRIMARY_CHANNELS if primary else 1)
        self.moments = dr.zeros(mi.Float, n * MOMENT_CHANNELS)
        dr.make_opaque(self.primary, self.moments)
        self._offset = mi.ScalarVector2f(crop_offset)
        # Opaque, so that a new resolution does not recompile the kernels.
        self._w = dr.opaque(mi.Int32, self.width)
        self._h = dr.opaque(mi.Int32, self.height)

    def frozen_constants(self) -> tuple:
        """What the waves that record these sums hold as constants (a
        frozen wave's key)."""
        return self.records_primary, self.width, self.height, tuple(self._offset)

    def frozen_arrays(self) -> tuple:
        """What the waves that record these sums read and write (a frozen
        wave's arrays)."""
        return self.primary, self.moments, self._w, self._h

    def pixel(self, pos: mi.Point2f) -> mi.UInt32:
        """The pixel a splat position falls in (clamped to the image)."""
        xy = mi.Point2i(dr.floor(pos - self._offset))
        x = dr.clip(xy.x, 0, self._w - 1)
        y = dr.clip(xy.y, 0, self._h - 1)
        return mi.UInt32(y * self._w + x)

    def add_primary(self, pos, si: mi.SurfaceInteraction3f, bsdf, active) -> None:
        """Add the features of the camera rays' hits. A miss, like a surface
        without a diffuse lobe, has albedo one (what it shows is its own
        colour), and no normal or distance. Nothing without ``primary``."""
        if not self.records_primary:
            return
        hit = si.is_valid()
        albedo = bsdf.eval_diffuse_reflectance(si, hit & active)
        albedo = dr.select(hit & (dr.max(albedo) > 0.0), albedo, 1.0)
        normal = dr.select(hit, si.sh_frame.n, 0.0)
        distance = dr.select(hit, si.t, 0.0)
        values = (albedo.x, albedo.y, albedo.z, normal.x, normal.y, normal.z, distance,
                  mi.Float(1.0))
        base = self.pixel(pos) * PRIMARY_CHANNELS
        for k, value in enumerate(values):
            dr.scatter_add(self.primary, value, base + k, active)

    def add_samples(self, pos, L: mi.Color3f, active) -> None:
        """Add the final radiance of these paths to the moments."""
        y = mi.luminance(L)
        base = self.pixel(pos) * MOMENT_CHANNELS
        for k, value in enumerate((L.x, L.y, L.z, y * y, mi.Float(1.0))):
            dr.scatter_add(self.moments, value, base + k, active)

    def relative_error(self, pos: mi.Point2f) -> mi.Float:
        """The estimated relative standard error of the mean luminance of the
        pixel ``pos`` falls in (the square root of its relMSE, as
        :func:`timebound.metrics.relmse` measures it), at most one; one where
        fewer than two samples ended there (nothing is known yet)."""
        base = self.pixel(pos) * MOMENT_CHANNELS
        r, g, b, y2, n = (dr.gather(mi.Float, self.moments, base + k)
                          for k in range(MOMENT_CHANNELS))
        y = mi.luminance(mi.Color3f(r, g, b)) / n
        variance_of_mean = dr.maximum(y2 / n - y * y, 0.0) / (n - 1.0)
        error = dr.sqrt(variance_of_mean / (y * y + 0.01))
        return dr.select(n > 1.0, dr.minimum(error, 1.0), 1.0)

    def moment_array(self) -> np.ndarray:
        """The moments as numpy (H x W x 5: RGB sums, sum of squared
        luminance, sample count)."""
        return np.array(self.moments, dtype=np.float32).reshape(self.height, self.width,
                                                                MOMENT_CHANNELS)

    def arrays(self) -> "PixelArrays":
        """The per-pixel averages as numpy arrays."""
        shape = (self.height, self.width)
        primary = (np.array(self.primary, dtype=np.float32).reshape(*shape, PRIMARY_CHANNELS)
                   if self.records_primary else np.zeros((*shape, PRIMARY_CHANNELS), np.float32))
        moments = self.moment_array()
        hits, samples = primary[..., 7], moments[..., 4]
        per_hit = 1.0 / np.maximum(hits, 1.0)[..., None]
        per_sample = 1.0 / np.maximum(samples, 1.0)[..., None]
        mean = moments[..., :3] * per_sample
        y = mean @ LUMINANCE
        with np.errstate(divide="ignore"):
            variance = np.where(samples > 1, np.maximum(moments[..., 3] * per_sample[..., 0]
                                                        - y * y, 0.0) / np.maximum(samples - 1, 1),
                                np.inf)
        return PixelArrays(albedo=primary[..., 0:3] * per_hit, normal=primary[..., 3:6] * per_hit,
                           distance=primary[..., 6] * per_hit[..., 0], hits=hits, mean=mean,
                           variance=variance.astype(np.float32), samples=samples)


@dataclass
class PixelArrays:
    """Per-pixel averages (H x W [x 3], float32), for users and notebooks:
    the camera rays' albedo, shading normal and distance and how many there
    were; the box-filtered mean radiance, the variance of its luminance
    (inf below two samples) and the number of samples."""

    albedo: np.ndarray
    normal: np.ndarray
    distance: np.ndarray
    hits: np.ndarray
    mean: np.ndarray
    variance: np.ndarray
    samples: np.ndarray
