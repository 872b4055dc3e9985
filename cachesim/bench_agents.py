"""Replay time against the number of agents (``make bench``; issue 13, item 12).

    python -m cachesim.bench_agents [--agents 100,200,400,800,1600] [--decisions 20] [--repeat 3]

Writes one synthetic episode per agent count, every agent with the same number of decisions
(one LLM call each, an environment event aimed at it every fifth decision, and one event aimed
at no agent per ten agents), reads it back, and replays it with ``agenticcache`` (lognormal
delays, seed 0) as a user calls it: ``first`` is the first ``cachesim.replay()`` of the episode
(it prepares the episode's arrays: the per-episode work in Python), ``again`` a second call
(the compiled kernel, metrics and result frames), each the fastest of ``--repeat`` rounds. Each is also given
per decision; ``growth`` is the per-decision time of ``first`` over that of the smallest count:
about 1 when time is linear in total decisions (the goal: at most :data:`GOAL_GROWTH` at 16x
the agents). It was about 16x from 100 to 1,600 agents when every agent scanned every event
(``EpisodeData.from_episode``), 122 s at 1,600 agents on a trace with more events.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GOAL_GROWTH = 2.0
"""The largest ``growth`` (per-decision time at the largest agent count over the smallest's)
that counts as linear: what load on a shared machine and cache effects may add."""

_TYPES = ("explore", "go to", "grasp", "put", "wait")


def write_many_agents(path: Path, n_agents: int, decisions: int, seed: int = 0) -> Path:
    """An episode of ``n_agents`` agents with ``decisions`` decisions each (see the module
    docstring), written with :class:`~cachesim.trace.TraceWriter`."""
    from cachesim.trace import Agent, EpisodeInfo, FieldSpec, TraceWriter

    rng = np.random.default_rng(seed)
    info = EpisodeInfo(benchmark="tdw-mat", episode_id=f"agents-{n_agents}", planner_model="gpt-5",
                       agents=tuple(Agent(f"a{k}", "agent") for k in range(n_agents)),
                       step_budget=40 * decisions + 100, seconds_per_step=0.5, plan_types=_TYPES,
                       metadata_fields=(FieldSpec("held", "int", 1),), success=False, subgoals_done=0,
                       subgoals_total=1, provenance={"generator": "cachesim.bench_agents", "seed": seed})
    events: list[tuple[int, str | None]] = []
    with TraceWriter(path, info) as w:
        for k in range(n_agents):
            agent = f"a{k}"
            step = t = 0
            for d in range(decisions):
                t = (t + 1 + int(rng.integers(0, 2))) % len(_TYPES)
                dur = int(rng.integers(5, 30))
                plan = f"{_TYPES[t]} <{d % 7}>"
                w.decision(agent, step=step, end_step=step + dur, plan=plan, plan_type=_TYPES[t],
                           metadata={"held": d % 2})
                w.llm_call(agent, step=step, latency_s=float(rng.uniform(1.0, 5.0)), input_tokens=500,
                           output_tokens=50, model="gpt-5", plan=plan, decision=d)
                if d % 5 == 4:
                    events.append((step + dur // 2, agent))
                step += dur
            if k % 10 == 0:
                events.append((int(rng.integers(0, 20 * decisions)), None))
        for step, agent in sorted(events, key=lambda e: e[0]):
            w.event(step=step, kind="target_taken", agent=agent)
        w.finish(success=False, subgoals_done=0)
    return path


def measure(n_agents: int, decisions: int, repeat: int, folder: Path) -> dict[str, float]:
    """Seconds to read, first replay and further replay of one episode of ``n_agents``, each
    the fastest of ``repeat`` rounds (a round reads the file anew, so its first replay prepares
    the episode again)."""
    import cachesim
    from cachesim.trace import read_episode

    path = write_many_agents(folder / f"agents-{n_agents}.mcap", n_agents, decisions)
    read, first, again = [], [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        ep = read_episode(path)
        t1 = time.perf_counter()
        cachesim.replay([ep], strategy="agenticcache", delay="lognormal", seed=0)
        t2 = time.perf_counter()
        cachesim.replay([ep], strategy="agenticcache", delay="lognormal", seed=0)
        again.append(time.perf_counter() - t2)
        read.append(t1 - t0)
        first.append(t2 - t1)
    return {"agents": n_agents, "decisions": ep.n_decisions, "read_s": min(read), "first_s": min(first),
            "again_s": min(again)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cachesim.bench_agents", description=__doc__.split("\n")[0])
    ap.add_argument("--agents", default="100,200,400,800,1600", help="agent counts, comma-separated")
    ap.add_argument("--decisions", type=int, default=20, help="decisions per agent")
    ap.add_argument("--repeat", type=int, default=3, help="rounds (read, first and second replay); the fastest of each is reported")
    args = ap.parse_args(argv)
    counts = sorted(int(x) for x in args.agents.split(","))
    import cachesim

    with tempfile.TemporaryDirectory(prefix="cachesim-bench-agents-") as tmp:
        folder = Path(tmp)
        # the kernel's compilation or load from its cache is not part of any count's time
        cachesim.replay([write_many_agents(folder / "warm.mcap", 2, 3)], strategy="agenticcache", delay="lognormal")
        print(f"agenticcache replay time by agents ({args.decisions} decisions per agent, lognormal, seed 0)")
        print(f"{'agents':>7} {'decisions':>9} {'read s':>8} {'first s':>8} {'again s':>8} "
              f"{'first us/dec':>12} {'again us/dec':>12} {'growth':>7}")
        base = None
        for n in counts:
            m = measure(n, args.decisions, args.repeat, folder)
            per_first = m["first_s"] / m["decisions"] * 1e6
            per_again = m["again_s"] / m["decisions"] * 1e6
            base = base or per_first
            print(f"{n:>7} {m['decisions']:>9} {m['read_s']:>8.3f} {m['first_s']:>8.3f} {m['again_s']:>8.3f} "
                  f"{per_first:>12.1f} {per_again:>12.1f} {per_first / base:>7.2f}", flush=True)
        growth = per_first / base
        verdict = "linear" if growth <= GOAL_GROWTH else "SUPERLINEAR"
        print(f"growth {growth:.2f} at {counts[-1] // counts[0]}x the agents: {verdict} (goal <= {GOAL_GROWTH})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
