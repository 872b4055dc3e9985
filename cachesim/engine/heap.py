"""Binary min-heaps of int64 rows, ordered by their first ``nk`` columns (the event queues).

A heap is a matrix ``H[capacity, width]`` with its size kept in ``S[at]`` of the job's scalars.
Keys are unique (they end with a per-job sequence number), so the order of events never
depends on the heap's internal layout.
"""

from __future__ import annotations

REFCOUNTED = ()
"""None of these functions allocates: all compile without reference counting
(:func:`cachesim.engine.link.refcounted`)."""


def less(H, i, j, nk):
    for c in range(nk):
        if H[i, c] != H[j, c]:
            return H[i, c] < H[j, c]
    return False


def swap(H, i, j):
    for c in range(H.shape[1]):
        x = H[i, c]
        H[i, c] = H[j, c]
        H[j, c] = x


def push(H, S, at, nk, row):
    """Push ``row``; False when the heap is full (nothing pushed)."""
    n = S[at]
    if n >= H.shape[0]:
        return False
    for c in range(H.shape[1]):
        H[n, c] = row[c]
    i = n
    while i > 0:
        p = (i - 1) >> 1
        if less(H, i, p, nk):
            swap(H, i, p)
            i = p
        else:
            break
    S[at] = n + 1
    return True


def pop(H, S, at, nk, out):
    """Move the smallest row into ``out`` and remove it (the heap must not be empty)."""
    n = S[at] - 1
    for c in range(H.shape[1]):
        out[c] = H[0, c]
        H[0, c] = H[n, c]
    S[at] = n
    i = 0
    while True:
        lft = 2 * i + 1
        if lft >= n:
            break
        m = lft
        if lft + 1 < n and less(H, lft + 1, lft, nk):
            m = lft + 1
        if less(H, m, i, nk):
            swap(H, i, m)
            i = m
        else:
            break
