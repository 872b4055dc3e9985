"""The policy of strategies that consult none: never predicts, never learns, holds nothing."""

from __future__ import annotations

from collections import namedtuple

import numpy as np

REFCOUNTED = ("alloc",)
"""The kernel functions here that allocate; the others compile without reference counting
(:func:`cachesim.engine.link.refcounted`)."""

NoData = namedtuple("NoData", ["unused"])
NoState = namedtuple("NoState", ["unused"])


def prepare(data, warm, cfg):
    return NoData(np.zeros(1, dtype=np.int64))


def pack(cfg):
    return np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.float64)


def entry_bytes(pd):
    return 0


def alloc(pd, ki, kf, n_agents, hint):
    return NoState(np.zeros(1, dtype=np.int64))


def context(ps, a):
    return 0


def executed(ps, pd, ki, a, t):
    pass


def predict(ps, pd, ki, kf, dr, a, ctx, row, exclude, relax, fast):
    return -1


def confirm(ps, pd, ki, kf, a, ctx, row, t, add):
    pass


def correct(ps, pd, ki, kf, a, ctx, row, answer, wrong, add, floor):
    pass


def insert(ps, pd, ki, kf, a, ctx, row, t, add):
    pass


def size(ps, a):
    return 0


def error(ps):
    return 0


def entries(ps, a):
    return []
