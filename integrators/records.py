"""The ray record: one slot of the pool, as a structure of Dr.Jit arrays.

A slot holds one path (the ray it traces next and the state Mitsuba's ``path``
integrator keeps between bounces) and at most one pending shadow ray, the one
cast from that path's latest vertex. The shadow ray carries the light it
brings if unoccluded (deferred mode), kept apart from the path's radiance
until the ray is traced together with the next bounce of its path (or at
once when the path ends there, or when the render settles at its deadline).
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi


class Records:
    """Structure of arrays; every field has one entry per slot."""

    DRJIT_STRUCT = {
        # The path: ray to trace next, throughput, radiance gathered so far.
        "o": mi.Point3f,
        "d": mi.Vector3f,
        "beta": mi.Color3f,
        "L": mi.Color3f,
        "eta": mi.Float,
        "depth": mi.UInt32,
        # Where the sample lands on the film, and which camera sample it is.
        "pos": mi.Point2f,
        "rank": mi.UInt32,
        # MIS state for an emitter hit by the next ray (as Mitsuba's path).
        "prev_p": mi.Point3f,
        "prev_pdf": mi.Float,
        "prev_delta": mi.Bool,
        "valid": mi.Bool,
        # Own random number stream (PCG32 state and increment).
        "rng_state": mi.UInt64,
        "rng_inc": mi.UInt64,
        "alive": mi.Bool,
        # The pending shadow ray and the light it carries.
        "s_o": mi.Point3f,
        "s_d": mi.Vector3f,
        "s_tmax": mi.Float,
        "s_c": mi.Color3f,
        "s_pending": mi.Bool,
    }

    def __init__(self, **fields):
        for name, value in fields.items():
            setattr(self, name, value)

    @classmethod
    def empty(cls, capacity: int) -> "Records":
        """A pool of free slots: no path alive, no shadow pending. Held in
        memory (not as literal zeros), so that the first wave compiles to the
        same kernel as every later one."""
        records = dr.zeros(cls, capacity)
        dr.make_opaque(records)
        return records

    def fields(self) -> dict:
        return {name: getattr(self, name) for name in type(self).DRJIT_STRUCT}

    @classmethod
    def slot_bytes(cls) -> int:
        """Bytes one slot occupies (booleans count as one byte)."""
        return sum({mi.Point3f: 12, mi.Vector3f: 12, mi.Color3f: 12, mi.Point2f: 8,
                    mi.Float: 4, mi.UInt32: 4, mi.UInt64: 8, mi.Bool: 1}[t]
                   for t in cls.DRJIT_STRUCT.values())


class SplitRecords(Records):
    """Records with room for one pending branch (``split_delta``): the ray,
    throughput, relative index and depth of a child that waits for its
    path to end (:mod:`timebound.integrators.split`)."""

    DRJIT_STRUCT = {
        **Records.DRJIT_STRUCT,
        "b_o": mi.Point3f,
        "b_d": mi.Vector3f,
        "b_beta": mi.Color3f,
        "b_eta": mi.Float,
        "b_depth": mi.UInt32,
        "b_pending": mi.Bool,
    }


def _with_film_weight(base: type) -> type:
    return type("Weighted" + base.__name__, (base,), {
        "__doc__": base.__doc__ + "\n\n    With the camera sample's weight on the film "
                   "(``film_weight``): a policy that gives a pixel several samples in "
                   "one pass weighs each by the inverse of their number.",
        "DRJIT_STRUCT": {**base.DRJIT_STRUCT, "film_weight": mi.Float}})


_WEIGHTED = {base: _with_film_weight(base) for base in (Records, SplitRecords)}


def record_type(split_delta: bool, film_weight: bool = False) -> type:
    """The record of a render: with a branch slot where it splits, and the
    sample's film weight where the policy weighs its samples."""
    base = SplitRecords if split_delta else Records
    return _WEIGHTED[base] if film_weight else base


#: Bytes one slot occupies without a branch slot.
SLOT_BYTES = Records.slot_bytes()
