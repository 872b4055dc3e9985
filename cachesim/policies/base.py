"""The policy registry and what a policy is.

A policy (a plan cache) is a frozen config dataclass registered in :data:`POLICIES` whose
``kernel`` names the module of its hooks, and whose ``structural`` names the knobs its
``prepare`` depends on. The module defines (``docs/plugins.md`` has a complete example):

``prepare(data, warm, cfg)``     per episode and warm start, in Python: read-only arrays
``pack(cfg)``                    the other knobs as ``(int64 vector, float64 vector)``
``entry_bytes(pd)``              bytes of one entry (the footprint is entries x this)
``alloc(pd, ki, kf, n_agents, hint)``  fresh caches of one job (the warm start loaded)
``context(ps, agent)``           the agent's n-gram context (an int the policy defines)
``executed(ps, pd, ki, agent, t)``    the agent started a plan of type ``t``
``predict(ps, pd, ki, kf, dr, agent, ctx, row, exclude, relax, fast)``  a plan type id, or
                                 :data:`MISS`; types in the bit mask ``exclude`` are not
                                 candidates, those in the bit mask ``fast`` are taken before
                                 any other; ``relax``: how to look up (:data:`RELAX_REPEAT`...)
``confirm(..., agent, ctx, row, t, add)``, ``correct(..., agent, ctx, row, answer, wrong, add, floor)``,
``insert(..., agent, ctx, row, t, add)``   learning from LLM answers: ``add`` is what the answer
                                 adds to its transition's count (1; CoELA's grasp and transport
                                 types 2), ``floor`` the count a lowered ``wrong`` entry keeps at
                                 least (0: dropped at 0)
``size(ps, agent)``, ``error(ps)``    entries held; 1 when the job needs a larger ``hint``
``entries(ps, agent)``           (Python) the cache's entries, for inspection

``row`` names the pending reference decision: its task state and executable plan types.
"""

from __future__ import annotations

from cachesim.registry import Registry

MISS = -1
"""What ``predict`` returns when the cache has no candidate."""

RELAX_REPEAT, RELAX_NO_RANGES, RELAX_BY_COUNT, RELAX_FROZEN, RELAX_FAST_RATE1 = 1, 2, 4, 8, 16
"""``predict``'s ``relax``, chosen by the strategy's loop model: 0, the policy's own lookup;
:data:`RELAX_REPEAT`, a second lookup after a miss that ignores the state filters and counts no
statistics (it repeats the first); :data:`RELAX_NO_RANGES`, a lookup that ignores the state
filters and counts statistics as the first does (a cache without range filters); plus the flags
:data:`RELAX_BY_COUNT`: rank the candidates by count alone; :data:`RELAX_FROZEN`: importance is
the warm start's selection rate, never updated (a type the warm start never saw: 0.5), and the
lookup counts no candidacy; :data:`RELAX_FAST_RATE1`: a candidate whose importance is 1.0 is
taken before any other (as a type of ``fast``). A policy without filters or ranking may ignore
them."""

POLICIES: Registry[type] = Registry("policy")
"""Policy name -> its config dataclass."""
