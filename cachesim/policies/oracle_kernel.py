"""The ``oracle`` policy (:class:`~cachesim.policies.agenticcache.OracleConfig`) as compiled hooks,
with the interface of :mod:`cachesim.policies.ngram`.

It predicts the pending decision's reference plan type (``data.ptype[row]``), a miss when that
type is in ``exclude``; it never learns, holds no entry (size 0, 0 bytes) and draws no random
number: the upper bound of any cache. The hooks that allocate nothing are compiled without
reference counting, as :mod:`cachesim.policies.ngram`'s (see its docstring).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from cachesim.episode_data import EpisodeData
from cachesim.policies.agenticcache import OracleConfig
from cachesim.warmstart import WarmStart

PolicyData = namedtuple("PolicyData", ["ptype"])
"""``ptype[rows]``: the reference plan type of each decision."""
PolicyState = namedtuple("PolicyState", ["s"])
"""``s[1]``: the error flag (always 0)."""


def prepare(data: EpisodeData, warm: WarmStart | None, cfg: OracleConfig) -> PolicyData:
    """The reference plan types (the warm start is not used)."""
    return PolicyData(np.asarray(data.ptype, dtype=np.int64))


def pack(cfg: OracleConfig) -> tuple[np.ndarray, np.ndarray]:
    """No knobs: one-element vectors (so that every policy's knobs have the same types)."""
    return np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.float64)


def entry_bytes(pd: PolicyData) -> int:
    return 0


def entries(ps: PolicyState, a: int) -> list[tuple[int, int, int, list[int], list[int]]]:
    return []


@njit
def alloc(pd, ki, kf, n_agents, hint):
    return PolicyState(np.zeros(1, dtype=np.int64))


@njit(_nrt=False)
def context(ps, a):
    return 0


@njit(_nrt=False)
def executed(ps, pd, ki, a, t):
    pass


@njit(_nrt=False)
def predict(ps, pd, ki, kf, dr, a, ctx, row, exclude, relax, fast):
    """The reference plan type of ``row``, or -1 when it is excluded."""
    t = pd.ptype[row]
    if (exclude >> t) & 1:
        return -1
    return t


@njit(_nrt=False)
def confirm(ps, pd, ki, kf, a, ctx, row, t, add):
    pass


@njit(_nrt=False)
def correct(ps, pd, ki, kf, a, ctx, row, answer, wrong, add, floor):
    pass


@njit(_nrt=False)
def insert(ps, pd, ki, kf, a, ctx, row, t, add):
    pass


@njit(_nrt=False)
def size(ps, a):
    return 0


@njit(_nrt=False)
def error(ps):
    return ps.s[0]
