"""timebound: a ray tracer that delivers, by a hard deadline, the best
estimate of the image it can. A Mitsuba 3 integrator (``timebound``) that
converges to what Mitsuba's ``path`` converges to.

``import timebound`` picks a libLLVM that Dr.Jit accepts, selects the
``llvm_ad_rgb`` variant unless a JIT RGB variant is already set, and registers
the ``timebound`` integrator, the ``classic`` BSDF and the ``classic_light``
emitter with Mitsuba.
"""

from . import _llvm

_llvm.configure()

import mitsuba as mi  # noqa: E402

SUPPORTED_VARIANTS = ("llvm_ad_rgb", "cuda_ad_rgb", "llvm_rgb", "cuda_rgb")


def set_variant(variant: str = "llvm_ad_rgb") -> None:
    """Switch Mitsuba's variant and register the plugins for it."""
    if variant not in SUPPORTED_VARIANTS:
        raise ValueError(f"timebound needs a JIT RGB variant ({', '.join(SUPPORTED_VARIANTS)}), "
                         f"got {variant!r}")
    mi.set_variant(variant)
    from . import classic
    from .integrators import register
    register()
    classic.register()


if mi.variant() is None:
    set_variant("llvm_ad_rgb")
elif mi.variant() in SUPPORTED_VARIANTS:
    set_variant(mi.variant())
else:
    raise ImportError(f"timebound needs a JIT RGB Mitsuba variant ({', '.join(SUPPORTED_VARIANTS)});"
                      f" the current variant is {mi.variant()!r}. Call mi.set_variant('llvm_ad_rgb')"
                      f" before importing timebound.")

from .analysis import SceneNeeds, analyze  # noqa: E402
from .api import Result, load, render, save_image, warmup  # noqa: E402
from .options import RenderOptions  # noqa: E402
from .policies import BUILTIN_POLICIES, Policy  # noqa: E402
from .report import Report  # noqa: E402

__all__ = ["render", "load", "warmup", "analyze", "SceneNeeds", "Result", "Report",
           "RenderOptions", "Policy",
           "BUILTIN_POLICIES", "save_image", "set_variant"]
__version__ = "0.1.0"
