"""The Mitsuba plugin: ``<integrator type="timebound">``.

A thin shell: it reads and validates its properties, and its ``render()``
hands the work to the scheduler, so ``mi.render`` and XML scenes use the
same code as :func:`timebound.render`.
"""

from __future__ import annotations

import time

import mitsuba as mi

from ..options import RenderOptions

#: Properties the plugin reads, with their defaults.
PROPERTIES = ("budget", "max_depth", "rr_depth", "hide_emitters", "shadows", "policy",
              "wave_size", "pool_capacity", "specialize", "reconstruct", "style",
              "background", "split_delta", "cutoff", "threads", "splats", "light_sampling")


def options_from_properties(props: mi.Properties) -> RenderOptions:
    defaults = RenderOptions()
    values = {}
    for name in PROPERTIES:
        if name in props:
            values[name] = props.get(name)
    return RenderOptions(**{**{n: getattr(defaults, n) for n in PROPERTIES}, **values})


class TimeboundIntegrator(mi.SamplingIntegrator):
    """Weight-ordered wavefront path tracing under a deadline."""

    def __init__(self, props: mi.Properties):
        super().__init__(props)
        self.options = options_from_properties(props)
        self.last_report = None

    def render(self, scene, sensor=0, seed=0, spp=0, develop=True, evaluate=True):
        from ..scheduler import render_scene
        start = time.perf_counter()
        if not develop:
            raise ValueError("timebound: develop=False is not supported")
        if isinstance(sensor, int):
            sensor = scene.sensors()[sensor]
        options = self.options.updated(seed=int(seed), spp=int(spp) or None)
        output = render_scene(scene, sensor, options, start=start)
        self.last_report = output.report
        return output.tensor

    def to_string(self):
        o = self.options
        return (f"TimeboundIntegrator[budget={o.budget}, max_depth={o.max_depth}, "
                f"rr_depth={o.rr_depth}, shadows={o.shadows}, policy={o.policy}, "
                f"reconstruct={o.reconstruct}, style={o.style}]")


def register() -> None:
    """Register ``timebound`` with Mitsuba for the current variant."""
    mi.register_integrator("timebound", lambda props: TimeboundIntegrator(props))
