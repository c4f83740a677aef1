"""One key per scene for what the process learns about it.

The cost models, the measured gains of the reconstructions, the emitters'
measured shares and the frozen waves' recordings live for the process, one
set per scene. ``id()`` names an object only while it lives: a scene loaded
after another has died may get its number, and with it, under ``id()``,
the other's cost models (waves sized for another scene's cost, the first
of its renders late by as much) and measured gains. So each scene gets a
number that no other scene gets (:func:`scene_key`); the scene is held here
(a frozen wave's recording holds constants of it) until a later call finds
this the only reference left, and then what was learnt about it is dropped
by the functions given to :func:`on_release`.

Mitsuba's scenes take no weak references, hence the reference count.
"""

from __future__ import annotations

import itertools
import sys

#: Scenes with a key, by id: (their key, the scene).
_scenes: dict = {}
_keys = itertools.count()
#: What forgets a released scene's key, one function per module that keeps
#: something under it.
_forgetters: list = []
#: ``sys.getrefcount`` of a held scene that nothing else refers to: the
#: tuple in _scenes, the loop's name, and the call's argument.
_ONLY_HELD_HERE = 3


def scene_key(scene) -> int:
    """This scene's key, the same for as long as it lives and never given
    to another scene; releases the scenes that nothing but this module
    refers to any more."""
    for ident, (key, held) in list(_scenes.items()):
        if sys.getrefcount(held) <= _ONLY_HELD_HERE:
            del _scenes[ident]
            for forget in _forgetters:
                forget(key)
    entry = _scenes.get(id(scene))
    if entry is None:
        entry = _scenes[id(scene)] = (next(_keys), scene)
    return entry[0]


def on_release(forget) -> None:
    """Call ``forget(key)`` when the scene of ``key`` is released."""
    _forgetters.append(forget)
