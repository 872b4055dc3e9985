"""Random draws of a replay: pre-drawn per (seed, episode), read by a cursor per lane.

Every random number the model uses comes from one of the streams of :data:`STREAMS`, each a
``numpy`` generator seeded by ``(seed, crc32(episode_id))`` and the stream's position (the streams the
first engine drew from, so its seeds keep their meaning). The replay draws them ahead of time into
read-only buffers shared by every lane of that seed and episode; each lane keeps its own cursor
per stream, so a lane consumes exactly the numbers it would consume replayed alone, whatever the
other lanes do. A lane that runs out of a buffer raises its ``need`` flag and stops; the caller
draws longer buffers (the same numbers, extended) and replays that lane again, so results never
depend on buffer sizes.

Buffers: ``U[stream, i]`` uniforms in [0, 1) of each stream; ``Z[i]`` standard normals of the
``delay`` stream (drawn by a second generator of that stream's seed: a lane uses either the
uniforms or the normals of ``delay``, never both).
"""

from __future__ import annotations

import zlib
from collections import namedtuple

import numpy as np
from numba import njit

from cachesim.seeds import check_seed

STREAMS: tuple[str, ...] = ("delay", "policy", "durations", "strategy")
S_DELAY, S_POLICY, S_DURATIONS, S_STRATEGY = range(4)
N_STREAMS = len(STREAMS)
C_NORMAL = N_STREAMS
"""The cursor of ``Z`` (after the uniform streams' cursors)."""

Draws = namedtuple("Draws", ["U", "Z", "cur", "need"])
"""One lane's view: shared buffers ``U``, ``Z``; its own ``cur[N_STREAMS + 1]``, ``need[1]``."""


def stream_seed(seed: int, episode_id: str, stream: int) -> np.random.SeedSequence:
    """The seed of one stream of one episode."""
    return np.random.SeedSequence([check_seed(seed), zlib.crc32(episode_id.encode())], spawn_key=(stream,))


def draw_buffers(seed: int, episode_id: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(U[N_STREAMS, n], Z[n])`` for one seed and episode (see the module docstring)."""
    U = np.empty((N_STREAMS, n), dtype=np.float64)
    for s in range(N_STREAMS):
        U[s] = np.random.default_rng(stream_seed(seed, episode_id, s)).random(n)
    Z = np.random.default_rng(stream_seed(seed, episode_id, S_DELAY)).standard_normal(n)
    return U, Z


@njit(_nrt=False)
def uniform(dr, stream):
    """The next uniform of ``stream`` (0.0 and ``need`` raised once the buffer is used up)."""
    i = dr.cur[stream]
    if i >= dr.U.shape[1]:
        dr.need[0] = 1
        return 0.0
    dr.cur[stream] = i + 1
    return dr.U[stream, i]


@njit(_nrt=False)
def normal(dr):
    """The next standard normal of the ``delay`` stream."""
    i = dr.cur[C_NORMAL]
    if i >= dr.Z.shape[0]:
        dr.need[0] = 1
        return 0.0
    dr.cur[C_NORMAL] = i + 1
    return dr.Z[i]
