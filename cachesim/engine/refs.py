"""The episode as the compiled replay holds it: :data:`~cachesim.episode_data.Ep` by reference.

Inside a compiled kernel, reading a namedtuple out of the job (``j.ep``) or passing it to a
function takes a reference on every array it holds (an atomic increment and decrement each, nine
for the episode); under a profiler (``perf``) ``NRT_incref``/``NRT_decref`` were about 40 % of a
replay. Held by reference, the episode costs one reference however many arrays it holds, and a
call passes one pointer instead of every field of every array. :func:`cachesim.engine.loop.run_lanes`
builds it from the namedtuple it is given; the plain-Python kernel uses the namedtuple itself
(:mod:`cachesim.engine.link` puts it in place of this name). A hook that receives the episode
(a delay model's ``sample``) may be compiled without reference counting all the same: it then
reads the fields without taking a reference (:mod:`cachesim.engine.borrow`). The draws stay a
namedtuple, as the policies' hooks that take them are compiled without reference counting.
"""

from __future__ import annotations

from numba import types
from numba.experimental import structref

from cachesim.engine.borrow import register_borrowing
from cachesim.episode_data import Ep


@register_borrowing
class EpRefType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class EpRef(structref.StructRefProxy):
    """:data:`~cachesim.episode_data.Ep`, held by reference."""


structref.define_proxy(EpRef, EpRefType, list(Ep._fields))


PLAIN = {"EpRef": Ep}
"""What the plain-Python kernel uses in place of these names."""
