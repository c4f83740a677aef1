"""The Dr.Jit side of timebound: ray records, the wave kernel, the plugin."""

from .records import Records, SLOT_BYTES
from .wave import CameraSetup, WaveSettings, run_wave
from .plugin import TimeboundIntegrator, register

__all__ = ["Records", "SLOT_BYTES", "CameraSetup", "WaveSettings", "run_wave",
           "TimeboundIntegrator", "register"]
