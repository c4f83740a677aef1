"""Threads follow the cores other processes leave free."""

import drjit as dr
import pytest

import timebound
from timebound import machine, planner

from conftest import shipped


@pytest.fixture
def restore_threads():
    count = dr.thread_count()
    yield
    dr.set_thread_count(count)
    machine._last = None


def _machine_with(monkeypatch, cores: int, others: list):
    """Readings of a machine of ``cores`` whose other processes keep
    ``others[k]`` cores busy in the k-th second; this process uses none."""
    monkeypatch.setattr(machine, "_cores", cores)
    state = {"k": 0, "busy": 0.0}

    def reading():
        k = state["k"]
        if k:
            state["busy"] += others[min(k - 1, len(others) - 1)]
        state["k"] += 1
        return float(k), state["busy"], 0.0
    monkeypatch.setattr(machine, "_reading", reading)
    monkeypatch.setattr(machine, "_last", None)


def test_a_busy_core_takes_a_thread_and_the_models_follow(monkeypatch, restore_threads):
    _machine_with(monkeypatch, cores=2, others=[1.0, 1.0, 0.1])
    dr.set_thread_count(2)
    model = planner.cost(("test", "machine"), "paths")
    per_lane = model.per_lane
    assert machine.adapt_threads() == 2          # first reading: nothing known yet
    assert not machine.cores_changed()
    assert machine.adapt_threads() == 1 == dr.thread_count()
    assert machine.cores_changed()
    assert model.per_lane == pytest.approx(2 * per_lane)
    assert machine.adapt_threads() == 1          # still busy
    assert not machine.cores_changed()
    assert machine.adapt_threads() == 2 == dr.thread_count()
    assert machine.cores_changed()
    assert model.per_lane == pytest.approx(per_lane)


def test_the_count_never_drops_below_one_nor_exceeds_the_cores(monkeypatch, restore_threads):
    _machine_with(monkeypatch, cores=2, others=[5.0, 0.0])
    dr.set_thread_count(2)
    machine.adapt_threads()
    assert machine.adapt_threads() == 1
    assert machine.adapt_threads() == 2


def test_threads_can_be_fixed(restore_threads):
    scene = shipped("cornell-box.xml", res=8)
    result = timebound.render(scene, spp=1, threads=1)
    assert result.report.threads == 1 == dr.thread_count()
    with pytest.raises(ValueError, match="threads"):
        timebound.render(scene, spp=1, threads=0)
