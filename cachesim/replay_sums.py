"""The compiled inner loop of :mod:`cachesim.metrics`: each replay's sums over its agents.

Every metric of a replay starts from its agents' counters (``engine.layout.C``) and its scalars
(``engine.layout.S``). This loop visits them once and returns, per agent, the float columns a
replay sums (its cost, its wait and its wait per miss times its misses); per replay, its summed
counters, those float sums, its wait per miss, wall-clock seconds, footprint and success under
its episode's rule; and the integer totals over every replay. The metrics build every column
and total from these arrays. One call replaces some fifty small array operations, which
dominated a ``replay()`` call on a folder of a few episodes.

The order of the float sums is a rule of its own: a replay's value is its first agent's value
plus the sum of the other agents' values, added in agent order, which is also the order in
which ``np.add.reduceat`` adds up to eight rows (the results' earlier arithmetic, so they round
the same). Integer sums are exact in any order.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cachesim.engine.layout import C, S

N_C = len(C)
IN_T, OUT_T, IN_D, OUT_D = int(C.IN_TOK_TARGET), int(C.OUT_TOK_TARGET), int(C.IN_TOK_DRAFT), int(C.OUT_TOK_DRAFT)
WAIT, MISS_WAIT, MISS = int(C.WAIT_US), int(C.MISS_WAIT_US), int(C.MISS)
SUBGOALS, ROWS_DONE, ENTRIES = int(C.SUBGOALS), int(C.ROWS_DONE), int(C.ENTRIES)
END_US, END_STEP = int(S.END_US), int(S.END_STEP)

COST, WAIT_S, MISS_WAIT_S, PER_MISS, FALLBACK_S, LATENCY_S, SUCCESS = range(7)
"""Columns of the per-replay floats: the sums of the per-agent ones (the first three), the wait
per miss, that wait times the misses, the wall-clock seconds and the success."""
FOOTPRINT, STEPS = N_C, N_C + 1
"""Columns of the integer totals after the counters' sums: bytes of the replays' cache entries
at their ends, and their steps."""
FRACTION, TOTAL, REF, ROWS, REACHES = range(5)
"""Columns of a replay's success rule inputs: whether the rule is the finished fraction, its
episode's sub-goals, the sub-goals its reference run finished, its reference decisions, whether
the reference run reaches the goal."""
US = 1_000_000


@njit(cache=True, nogil=True)
def replay_sums(c: np.ndarray, s: np.ndarray, entry_bytes: np.ndarray, starts: np.ndarray, n_agents: np.ndarray,
                rates: np.ndarray, rate_of: np.ndarray, rule: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Agent rows ``c[starts[r]:starts[r] + n_agents[r]]`` of each replay ``r`` (``s[r]``: its
    scalars, ``entry_bytes[r]``: the bytes of one of its cache entries): per agent its float
    columns (``rates[rate_of[row]]``: USD per 1M tokens of the target's input and output, then of
    the draft's); per replay its summed counters and its floats (:data:`COST`...; ``rule[r]``:
    its success rule's inputs, :data:`FRACTION`...); the totals of the counters, footprints and
    steps; and the first negative counter (``row * N_C + column``; -1: none, else 64-bit
    arithmetic wrapped)."""
    n_rows = c.shape[0]
    n = starts.shape[0]
    f = np.empty((n_rows, 3), dtype=np.float64)
    sc = np.zeros((n, N_C), dtype=np.int64)
    fs = np.empty((n, 7), dtype=np.float64)
    tot = np.zeros(N_C + 2, dtype=np.int64)
    neg = -1
    for k in range(n_rows):
        p = rates[rate_of[k]]
        cost = (c[k, IN_T] * p[0] + c[k, OUT_T] * p[1]) / 1e6 + (c[k, IN_D] * p[2] + c[k, OUT_D] * p[3]) / 1e6
        f[k, COST] = cost
        f[k, WAIT_S] = c[k, WAIT] / US
        m = c[k, MISS]
        f[k, MISS_WAIT_S] = c[k, MISS_WAIT] / US / m * m if m != 0 else 0.0
    for r in range(n):
        first = starts[r]
        for j in range(N_C):
            acc = 0
            for k in range(first, first + n_agents[r]):
                x = c[k, j]
                if x < 0 and neg == -1:
                    neg = k * N_C + j
                acc += x
            sc[r, j] = acc
            tot[j] += acc
        for j in range(3):
            if n_agents[r] == 0:
                fs[r, j] = 0.0
            elif n_agents[r] == 1:
                fs[r, j] = f[first, j]
            else:
                rest = f[first + 1, j]
                for k in range(first + 2, first + n_agents[r]):
                    rest += f[k, j]
                fs[r, j] = f[first, j] + rest
        m = sc[r, MISS]
        fs[r, PER_MISS] = fs[r, MISS_WAIT_S] / m if m != 0 else 0.0
        fs[r, FALLBACK_S] = fs[r, PER_MISS] * m
        fs[r, LATENCY_S] = s[r, END_US] / US
        done = sc[r, SUBGOALS]
        if rule[r, FRACTION]:
            fs[r, SUCCESS] = done / rule[r, TOTAL] if rule[r, TOTAL] != 0 else 0.0
        else:
            complete = done >= rule[r, REF] and (rule[r, REF] > 0 or sc[r, ROWS_DONE] == rule[r, ROWS])
            fs[r, SUCCESS] = 1.0 if rule[r, REACHES] and complete else 0.0
        tot[FOOTPRINT] += sc[r, ENTRIES] * entry_bytes[r]
        tot[STEPS] += s[r, END_STEP]
    return f, sc, fs, tot, neg
