"""Record BabyAI episodes planned by minigrid's ``BabyAIBot`` as v1 traces.

The bot is a hierarchical planner: its subgoal stack (``GoNextTo``, ``Open``, ``Pickup``,
``Drop``, ``Close``, ``Explore``) is a high-level plan sequence written by people outside this
project, run on a real environment. Every change of its active subgoal is recorded as a planning
decision (see :mod:`cachesim.envs.babyai_run` for the exact rules); the task state, the plans'
ends and outcomes and the episode's success all come from the run.

What is simulated, and says so in every episode's provenance: the LLM calls. For each decision a
prompt is rendered from the observation and the mission as an LLM planner would get it
(:mod:`cachesim.envs.babyai_text`), its input tokens estimated as ``ceil(characters / 4)``, and
the output tokens and latency drawn from the named model's preset in
:mod:`cachesim.llm_models`. ``error_rate`` optionally degrades the answers (a wrong subgoal
first, then the bot's); ``error_rate_of(model)`` gives the preset's ``waste_rate``, so smaller
models err more.

Assumptions, each a config field:

* ``latency_family="behavior"``: BabyAI prompts are text only, like BEHAVIOR-1K's (COHERENT's)
  text prompts (5.2-7.1 s per call in the paper), while the ``tdw`` family (9-29 s) includes
  vision-language overhead that a text grid world does not have.
* ``seconds_per_step=1.0``: a BabyAI step is one primitive action (one cell forward, a quarter
  turn, pick up, drop, toggle), about a second for an indoor mobile robot at 0.5 m/s on a
  0.5 m grid.
* ``history=8``: the prompt lists the last 8 plans with their outcomes.

The step budget is the level's own ``max_steps``; one agent, ``bot`` with role ``babyai-bot``.

Determinism: episode *k* of ``(level, seed)`` gets a :class:`numpy.random.SeedSequence` of
``(seed, k, crc32(level))`` whose three children give the environment seed, the LLM draws and
the answer degradation. The model is not part of it, so every model sees the same scenes; the
same arguments and package versions give the same bytes.

``minigrid`` is an optional extra: this module imports it only when a recording starts.
"""

from __future__ import annotations

import difflib
import importlib.metadata
import math
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cachesim.envs import INSTALL_HINT, import_extra
from cachesim.envs.babyai_vocab import AGENT, PLAN_TYPES
from cachesim.errors import ConfigError
from cachesim.llm_models import get_model
from cachesim.seeds import check_seed
from cachesim.trace.episode import EpisodeInfo, FieldSpec

RECORDER = "cachesim.envs.babyai"
RECORDER_VERSION = "1.1"
"""Bump when the same arguments and package versions would give different episodes. 1.1: trace
format 1.2 (``productive``, call purposes, ``end_step``, the sync wall clock) and the token
presets per prompt family; 1.0 wrote format 1.0."""

METADATA_FIELDS: tuple[FieldSpec, ...] = (
    FieldSpec("step", "int", 2, "environment step count at the decision"),
    FieldSpec("carrying", "bool", 1, "the agent holds an object"),
    FieldSpec("doors_opened", "int", 1, "doors open now that were closed when the episode began"),
    FieldSpec("objects_seen", "int", 1, "keys, balls and boxes seen so far"),
    FieldSpec("subgoals_done", "int", 1, "action instructions of the mission the verifier has seen done"),
)

DEFAULT_LEVEL = "BabyAI-BossLevel-v0"

BUNDLE_LEVELS: tuple[str, ...] = (
    "BabyAI-GoToLocal-v0", "BabyAI-UnlockPickup-v0", "BabyAI-KeyCorridorS3R3-v0",
    "BabyAI-SynthLoc-v0", "BabyAI-BossLevel-v0",
)
BUNDLE_EPISODES = 4
BUNDLE_SEED = 0
BUNDLE_MODEL = "gpt-5"


@dataclass(frozen=True)
class BabyAIConfig:
    """What to record: ``episodes`` episodes of one level; see the module doc for the defaults."""

    level: str = DEFAULT_LEVEL
    episodes: int = 10
    seed: int = 0
    model: str = "gpt-5"
    error_rate: float = 0.0
    latency_family: str = "behavior"
    seconds_per_step: float = 1.0
    history: int = 8

    def __post_init__(self) -> None:
        if self.episodes < 0:
            raise ConfigError(f"episodes must be >= 0; got {self.episodes!r}")
        check_seed(self.seed)
        if not (0.0 <= self.error_rate < 1.0):
            raise ConfigError(f"error_rate must be in [0, 1); got {self.error_rate!r}")
        if not (math.isfinite(self.seconds_per_step) and self.seconds_per_step > 0):
            raise ConfigError(f"seconds_per_step must be finite and > 0; got {self.seconds_per_step!r}")
        if self.history < 0:
            raise ConfigError(f"history must be >= 0; got {self.history!r}")
        preset = get_model(self.model)
        if self.latency_family not in preset.latency:
            raise ConfigError(f"model {self.model!r} has no latency family {self.latency_family!r} "
                              f"(known: {', '.join(sorted(preset.latency))})")


def error_rate_of(model: str) -> float:
    """The documented error rate of a model: its preset's ``waste_rate`` (gpt-5 0.05,
    gpt-5-mini 0.10, gpt-5-nano 0.18)."""
    return get_model(model).waste_rate


def _gym() -> Any:
    import_extra("minigrid", "recording BabyAI episodes")
    return import_extra("gymnasium", "recording BabyAI episodes")


def babyai_levels() -> list[str]:
    """Every BabyAI level minigrid registers, sorted."""
    gym = _gym()
    return sorted(k for k in gym.registry if k.startswith("BabyAI-"))


def check_level(level: str) -> None:
    """Raise :class:`ConfigError` for a name minigrid does not register as a BabyAI level; the
    message suggests the closest names and lists a few valid ones."""
    levels = babyai_levels()
    if level in levels:
        return
    close = difflib.get_close_matches(level, levels, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    examples = [lv for lv in (DEFAULT_LEVEL, *BUNDLE_LEVELS, "BabyAI-GoToRedBall-v0") if lv in levels]
    examples = list(dict.fromkeys(examples))[:6]
    raise ConfigError(
        f"unknown BabyAI level {level!r}{hint} (minigrid registers {len(levels)} levels, e.g. "
        f"{', '.join(examples)}; `cachesim record babyai --list-levels` lists them all)"
    )


def episode_id(level: str, model: str, seed: int, index: int) -> str:
    """Stable id and file stem of a recorded episode, e.g. ``BabyAI-BossLevel-v0-gpt-5-s0-e003``."""
    return f"{level}-{model}-s{seed}-e{index:03d}"


def episode_streams(level: str, seed: int, index: int) -> tuple[int, np.random.Generator, np.random.Generator]:
    """``(environment seed, LLM-draw generator, answer-degradation generator)`` of one episode."""
    env_ss, llm_ss, answer_ss = np.random.SeedSequence([seed, index, zlib.crc32(level.encode())]).spawn(3)
    return int(env_ss.generate_state(1)[0]), np.random.default_rng(llm_ss), np.random.default_rng(answer_ss)


def _versions() -> dict[str, str]:
    return {f"{p}_version": importlib.metadata.version(p) for p in ("minigrid", "gymnasium")}


def record_episode(config: BabyAIConfig, index: int, out_dir: str | Path) -> Path:
    """Record episode ``index`` of ``config`` to ``out_dir/<episode id>.mcap``; returns the path."""
    gym = _gym()
    check_level(config.level)
    from cachesim.envs.babyai_run import EpisodeRecorder
    from cachesim.synth.generator import SimEpisode, write_episode

    preset = get_model(config.model)
    env_seed, llm_rng, answer_rng = episode_streams(config.level, config.seed, index)
    env = gym.make(config.level)
    try:
        if config.error_rate > 0:
            _check_done_is_noop()
        run = EpisodeRecorder(env, level=config.level, preset=preset, latency_family=config.latency_family,
                              seconds_per_step=config.seconds_per_step, error_rate=config.error_rate,
                              history=config.history, llm_rng=llm_rng, answer_rng=answer_rng).run(env_seed)
    finally:
        env.close()
    eid = episode_id(config.level, config.model, config.seed, index)
    info = EpisodeInfo(
        benchmark=config.level,
        episode_id=eid,
        planner_model=config.model,
        agents=(AGENT,),
        step_budget=run.max_steps,
        seconds_per_step=config.seconds_per_step,
        plan_types=PLAN_TYPES,
        metadata_fields=METADATA_FIELDS,
        success=run.success,
        subgoals_done=run.subgoals_done,
        subgoals_total=run.subgoals_total,
        provenance={
            "recorder": RECORDER, "recorder_version": RECORDER_VERSION, "environment": "minigrid",
            **_versions(), "level": config.level, "mission": run.mission, "seed": config.seed,
            "episode_index": index, "env_seed": env_seed, "end": run.end,
            "planner": "minigrid BabyAIBot (a scripted planner, not an LLM); decisions are its subgoal changes",
            "llm_calls": (f"simulated: prompt rendered from the observation and mission, input tokens = "
                          f"ceil(characters / 4); output tokens and latency drawn from the {config.model} "
                          f"preset, family {config.latency_family}"),
            "model": config.model, "latency_family": config.latency_family,
            "error_rate": config.error_rate, "wrong_answers": run.wrong_answers,
            "history": config.history,
            "assumptions": "seconds_per_step and latency_family are assumptions (cachesim.envs.babyai)",
        },
    )
    sim = SimEpisode(info, tuple(run.decisions), tuple(run.calls), tuple(run.events), run.end_step)
    return write_episode(sim, Path(out_dir) / f"{eid}.mcap")


def _check_done_is_noop() -> None:
    verifier = import_extra("minigrid.envs.babyai.core.verifier", "recording BabyAI episodes")
    if verifier.use_done_actions:
        raise ConfigError("degraded answers idle with BabyAI's 'done' action, which the environment "
                          "variable BABYAI_DONE_ACTIONS turns into a mission-ending action; unset it "
                          "or record with error_rate=0")


def record_babyai(config: BabyAIConfig, out_dir: str | Path) -> list[Path]:
    """Record ``config.episodes`` episodes (indices 0, 1, ...) into ``out_dir``."""
    check_level(config.level)
    return [record_episode(config, k, out_dir) for k in range(config.episodes)]


def bundle_babyai(out_dir: str | Path) -> list[Path]:
    """Write the small bundled corpus (``traces/babyai/``): :data:`BUNDLE_EPISODES` episodes of
    each of :data:`BUNDLE_LEVELS` with :data:`BUNDLE_MODEL`, plus a README; older ``*.mcap``
    files in ``out_dir`` that the bundle no longer has are removed."""
    out = Path(out_dir)
    paths = [p for level in BUNDLE_LEVELS
             for p in record_babyai(BabyAIConfig(level=level, episodes=BUNDLE_EPISODES, seed=BUNDLE_SEED,
                                                 model=BUNDLE_MODEL), out)]
    keep = {p.name for p in paths}
    for stale in out.glob("*.mcap"):
        if stale.name not in keep:
            stale.unlink()
    versions = ", ".join(f"{k.removesuffix('_version')} {v}" for k, v in _versions().items())
    (out / "README.md").write_text(
        "# BabyAI traces\n\n"
        f"Recorded by `cachesim.envs.babyai.bundle_babyai` (recorder {RECORDER_VERSION}; {versions}): "
        f"{BUNDLE_EPISODES} episodes of each of {', '.join(BUNDLE_LEVELS)}, seed {BUNDLE_SEED}, "
        f"planner {BUNDLE_MODEL}, no degraded answers.\n\n"
        "The plans are minigrid's `BabyAIBot` subgoals on the real environment; the LLM calls are "
        "simulated (see each episode's provenance). Regenerate with `make traces` "
        f"(needs `{INSTALL_HINT}`); the same package versions give the same bytes.\n"
    )
    return paths
