"""What the process learns about a scene is its own: a scene made after
another died never inherits it (Python may give it the dead one's id), and
it is dropped with the scene."""

import gc

import timebound
from timebound import gain, identity, planner
from timebound.integrators import lights

from conftest import shipped


def _learnt_under(key) -> dict:
    return {"cost models": any(k[0] == key for k in planner._costs),
            "emitter shares": key in lights._measured}


def test_a_scene_keeps_its_key_and_a_dead_scenes_state_goes_with_it():
    first = shipped("two-spheres.xml", res_x=32, res_y=24)
    key = identity.scene_key(first)
    assert identity.scene_key(first) == key
    timebound.render(first, spp=1)            # (no deadline: the emitters' shares are measured)
    timebound.render(first, budget=0.05, spp=64)
    assert _learnt_under(key) == {"cost models": True, "emitter shares": True}
    gain._measured[key] = (0.5,)              # (as warm-up's calibration leaves it)
    del first
    gc.collect()
    second = shipped("two-spheres.xml", res_x=32, res_y=24)
    second_key = identity.scene_key(second)   # (releases the first)
    assert second_key != key
    assert _learnt_under(key) == {"cost models": False, "emitter shares": False}
    assert gain.measured(key) is None
    # The new scene starts from the priors: its first waves are probes.
    assert planner.cost(second_key, "paths").samples == 0
    waves = timebound.render(second, budget=0.2, spp=64).report.wave_sizes
    assert waves and waves[0] <= planner.PROBE_WAVE
