"""LLM delay models: how long a planner query takes in the replay, chosen by name and seeded.

A delay model answers one question: a query about reference decision ``row``, answered by the
target (planner) or the draft model and issued at wall time ``now_us``, arrives after how many
microseconds. Each registered name maps to a frozen config dataclass; ``kernel`` names the
module of its hooks (``pack``, ``alloc``, ``sample``, see ``docs/plugins.md``). The built-in
models share one set of hooks in this module, told apart by a tag in their packed knobs, so
lanes with different delay models replay together.

Models
------
``recorded``    the latency the trace recorded for the decision's own call(s); for another
                model than the trace's planner, scaled by the presets' median ratio.
``constant``    a fixed latency (default: the preset median of the model and benchmark family).
``lognormal``   per-model lognormal from :mod:`cachesim.llm_models` (median, sigma per family).
``ttft+tpot``   time to first token plus time per output token, using the call's recorded
                output tokens (presets give both times).
``empirical``   resample the episode's recorded call latencies uniformly.
``queue``       k concurrent slots and/or a requests-per-minute limit shared by all agents of
                the episode, on top of another model (its service time).

A query stands for the decision's recorded calls (a TDW-MAT message: 2; a BEHAVIOR-1K turn: the
oracle's and the robot's): every model but ``recorded`` (which takes their recorded sum) draws
one latency per call, served one after the other, and adds them up.

Draws come from the ``delay`` stream (:mod:`cachesim.draws`): normals for
``lognormal``, uniforms for ``empirical``.

Presets and their sources are in :mod:`cachesim.llm_models` (the paper's measured 9-29 s on TDW,
5.2-7.1 s on BEHAVIOR-1K; per-model medians are that module's stated assumptions).
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from cachesim.draws import S_DELAY, normal, uniform
from cachesim.episode_data import (
    EP_FALLBACK_LAT,
    MODEL_DRAFT_OWN,
    MODEL_ORACLE,
    MODEL_OWN,
    US,
    EpisodeData,
    R,
    model_ratio,
)
from cachesim.errors import ConfigError
from cachesim.llm_models import get_model
from cachesim.registry import Registry
from cachesim.spec import parse_spec, resolve_config
from cachesim.trace.schema import MAX_LATENCY_S

REFCOUNTED = ("alloc",)
"""The kernel functions here that allocate; the others compile without reference counting
(:func:`cachesim.engine.link.refcounted`)."""

DELAYS: Registry[type] = Registry("delay model")
"""Delay model name -> its config dataclass."""

T_RECORDED, T_CONSTANT, T_LOGNORMAL, T_TTFT_TPOT, T_EMPIRICAL = range(5)
K_TAG, K_SLOTS, K_RPM_LIMIT, K_RPM_WINDOW = range(4)
N_KI = 4
F_SCALE = 0
F_MODEL = 1
"""Per model ``m`` (target 0, draft 1), ``kf[F_MODEL + 4 * m + i]``: three parameters of the
tag and whether ``m`` is the trace's planner."""
N_KF = F_MODEL + 8



MAX_SCALE = 1000.0
"""The largest ``scale`` of the recorded delay. With the per-call bounds below and the trace
format's (:data:`~cachesim.trace.schema.MAX_LATENCY_S`), a call's latency stays far from the
range of the replay's 64-bit microsecond clock."""
MAX_SIGMA = 4.0
"""The largest lognormal ``sigma`` (e**(4 x 6) is already 10**10 times the median)."""
MAX_TPOT_S = 60.0
"""The largest time per output token of ``ttft+tpot``."""


def _bounded(what: str, value: float | None, top: float, *, positive: bool = False) -> None:
    """Refuse a parameter that is not finite, negative (or zero, when ``positive``), or above ``top``."""
    if value is None:
        return
    ok = (value > 0 if positive else value >= 0) and math.isfinite(value) and value <= top
    if not ok:
        raise ConfigError(f"{what} must be finite, {'> 0' if positive else '>= 0'} and at most {top:g}; got {value!r}")


def _to_us(seconds: float) -> int:
    return max(0, int(round(seconds * US)))


class _Builtin:
    """What the built-in configs share: their hooks are this module's."""

    kernel: ClassVar[str] = __name__

    def params(self, data: EpisodeData, model: str) -> tuple[float, float, float]:
        raise NotImplementedError

    tag: ClassVar[int] = -1


@DELAYS.register("recorded")
@dataclass(frozen=True)
class RecordedDelay(_Builtin):
    """The trace's own latency for the decision (``scale`` multiplies it)."""

    name: ClassVar[str] = "recorded"
    tag: ClassVar[int] = T_RECORDED
    scale: float = 1.0

    def __post_init__(self) -> None:
        _bounded("recorded delay: scale", self.scale, MAX_SCALE)

    def params(self, data: EpisodeData, model: str) -> tuple[float, float, float]:
        return model_ratio(model, data.planner_model, "latency", data.family), 0.0, 0.0


@DELAYS.register("constant")
@dataclass(frozen=True)
class ConstantDelay(_Builtin):
    """Every query takes ``seconds`` (default: the model's preset median for the family)."""

    name: ClassVar[str] = "constant"
    tag: ClassVar[int] = T_CONSTANT
    seconds: float | None = None

    def __post_init__(self) -> None:
        _bounded("constant delay: seconds", self.seconds, MAX_LATENCY_S)

    def params(self, data: EpisodeData, model: str) -> tuple[float, float, float]:
        s = self.seconds if self.seconds is not None else get_model(model).latency[data.family].median
        return float(_to_us(s)), 0.0, 0.0


@DELAYS.register("lognormal")
@dataclass(frozen=True)
class LognormalDelay(_Builtin):
    """Lognormal latency per model: preset median and sigma of the benchmark family, unless
    ``median_s`` / ``sigma`` override them for every model."""

    name: ClassVar[str] = "lognormal"
    tag: ClassVar[int] = T_LOGNORMAL
    median_s: float | None = None
    sigma: float | None = None

    def __post_init__(self) -> None:
        _bounded("lognormal delay: median_s", self.median_s, MAX_LATENCY_S, positive=True)
        _bounded("lognormal delay: sigma", self.sigma, MAX_SIGMA)

    def params(self, data: EpisodeData, model: str) -> tuple[float, float, float]:
        ln = get_model(model).latency[data.family]
        med = self.median_s if self.median_s is not None else ln.median
        sig = self.sigma if self.sigma is not None else ln.sigma
        return math.log(med * US), sig, 0.0


@DELAYS.register("ttft+tpot")
@dataclass(frozen=True)
class TtftTpotDelay(_Builtin):
    """``ttft + tpot * output tokens`` of the decision's recorded call (tokens scaled to the
    model by the presets); both times default to the model's presets for the family."""

    name: ClassVar[str] = "ttft+tpot"
    tag: ClassVar[int] = T_TTFT_TPOT
    ttft_s: float | None = None
    tpot_s: float | None = None

    def __post_init__(self) -> None:
        _bounded("ttft+tpot delay: ttft_s", self.ttft_s, MAX_LATENCY_S)
        _bounded("ttft+tpot delay: tpot_s", self.tpot_s, MAX_TPOT_S)

    def params(self, data: EpisodeData, model: str) -> tuple[float, float, float]:
        preset = get_model(model)
        ttft = self.ttft_s if self.ttft_s is not None else preset.ttft_s[data.family]
        tpot = self.tpot_s if self.tpot_s is not None else preset.tpot_s(data.family)
        return ttft, tpot, model_ratio(model, data.planner_model, "output_tokens", data.family)


@DELAYS.register("empirical")
@dataclass(frozen=True)
class EmpiricalDelay(_Builtin):
    """Resample the episode's recorded call latencies (uniformly, with replacement); for a
    model other than the trace's planner, scaled by the presets' median ratio."""

    name: ClassVar[str] = "empirical"
    tag: ClassVar[int] = T_EMPIRICAL

    def params(self, data: EpisodeData, model: str) -> tuple[float, float, float]:
        if not data.call_latencies_us:
            raise ConfigError(f"empirical delay: episode {data.info.episode_id!r} records no LLM call latency to resample")
        return model_ratio(model, data.planner_model, "latency", data.family), 0.0, 0.0


MAX_QUEUE = 100_000
"""The most ``slots`` (and ``rpm``) a queue may have: the kernel keeps one entry per slot (and per
request start within a minute), and beyond an episode's agents more change nothing."""


@DELAYS.register("queue")
@dataclass(frozen=True)
class QueueDelay:
    """A shared LLM endpoint: ``slots`` concurrent requests and/or at most ``rpm`` request
    starts per minute for all agents of an episode; a request's service time comes from
    ``base`` (a delay spec) and its latency includes the time it queued."""

    name: ClassVar[str] = "queue"
    kernel: ClassVar[str] = __name__
    base: str = "lognormal"
    slots: int | None = None
    rpm: float | None = None

    def __post_init__(self) -> None:
        if self.slots is None and self.rpm is None:
            raise ConfigError("queue delay: give slots=K and/or rpm=R (requests per minute)")
        if self.slots is not None and not 1 <= self.slots <= MAX_QUEUE:
            raise ConfigError(f"queue delay: slots must be between 1 and {MAX_QUEUE}; got {self.slots!r}")
        if self.rpm is not None and not 0 < self.rpm <= MAX_QUEUE:
            raise ConfigError(f"queue delay: rpm must be > 0 and at most {MAX_QUEUE}; got {self.rpm!r}")
        if self.rpm is not None and math.floor(self.rpm) < 1:
            raise ConfigError(f"queue delay: rpm={self.rpm!r} admits no request in a minute")
        if parse_spec(self.base)[0] == "queue":
            raise ConfigError("queue delay: base must not itself be a queue")
        if not isinstance(delay_config(self.base), _Builtin):
            raise ConfigError(f"queue delay: base must be a built-in delay model; got {self.base!r}")


def delay_config(spec: Any) -> Any:
    """A delay config from a spec string (``"lognormal"``, ``"constant:seconds=0"``,
    ``"queue:base=recorded,slots=2"``) or a config instance (returned as is)."""
    return resolve_config(DELAYS, spec)


# ---- hooks --------------------------------------------------------------------------------

DelayState = namedtuple("DelayState", ["free", "starts", "n_starts"])
"""The shared endpoint of ``queue``: when each slot frees, and the last request starts (a ring
of ``rpm`` entries)."""


def pack(cfg: Any, data: EpisodeData, models: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    """The knobs of ``cfg`` for an episode whose target and draft models are ``models``."""
    ki = np.zeros(N_KI, dtype=np.int64)
    kf = np.zeros(N_KF, dtype=np.float64)
    base = cfg
    if isinstance(cfg, QueueDelay):
        base = delay_config(cfg.base)
        ki[K_SLOTS] = cfg.slots or 0
        if cfg.rpm:
            limit = int(math.floor(cfg.rpm))
            ki[K_RPM_LIMIT] = limit
            ki[K_RPM_WINDOW] = int(round(60 * US * (limit / cfg.rpm)))
    ki[K_TAG] = base.tag
    kf[F_SCALE] = getattr(base, "scale", 1.0)
    for m, name in enumerate(models):
        p = base.params(data, name)
        o = F_MODEL + 4 * m
        kf[o:o + 3] = p
        kf[o + 3] = 1.0 if name == data.planner_model else 0.0
    return ki, kf


def alloc(dki, dkf, n_agents):
    return DelayState(np.zeros(max(dki[K_SLOTS], 1), dtype=np.int64), np.zeros(max(dki[K_RPM_LIMIT], 1), dtype=np.int64),
                      np.zeros(1, dtype=np.int64))


def service(dki, dkf, dr, ep, a, row, m):
    """The latency of the base model, without queueing (``m``: the target, the draft, or a part of the
    row's calls answered by the target, MODEL_ORACLE or MODEL_OWN, or by the draft, MODEL_DRAFT_OWN)."""
    tag = dki[K_TAG]
    o = F_MODEL + 4 * (m if m < 2 else (1 if m == MODEL_DRAFT_OWN else 0))
    p0 = dkf[o]
    p1 = dkf[o + 1]
    p2 = dkf[o + 2]
    planner = dkf[o + 3] != 0.0
    calls = ep.R[row, R.N_CALLS]
    lat = ep.R[row, R.LAT_US]
    if m == MODEL_ORACLE:
        calls = ep.R[row, R.ORACLE_CALLS]
        lat = ep.R[row, R.ORACLE_LAT_US]
    elif m == MODEL_OWN or m == MODEL_DRAFT_OWN:
        calls -= ep.R[row, R.ORACLE_CALLS]
        lat -= ep.R[row, R.ORACLE_LAT_US]
    if tag == T_RECORDED:
        base = lat if calls else ep.I[EP_FALLBACK_LAT]
        if planner:
            return np.int64(round(base * dkf[F_SCALE]))
        return np.int64(round(base * p0 * dkf[F_SCALE]))
    if calls < 1:
        calls = 1
    if tag == T_CONSTANT:
        return np.int64(p0) * calls
    total = np.int64(0)
    for _ in range(calls):
        if tag == T_LOGNORMAL:
            total += np.int64(math.exp(p0 + p1 * normal(dr)))
        elif tag == T_TTFT_TPOT:
            v = round((p0 + p1 * ep.OUTPC[row] * p2) * US)
            total += np.int64(v) if v > 0 else np.int64(0)
        else:
            pool = ep.CALL_LAT
            v = pool[np.int64(uniform(dr, S_DELAY) * pool.shape[0])]
            total += v if planner else np.int64(round(v * p0))
    return total


def sample(ds, dki, dkf, dr, ep, now, a, row, m):
    """The latency of a query issued at ``now`` (queueing included)."""
    svc = service(dki, dkf, dr, ep, a, row, m)
    slots = dki[K_SLOTS]
    limit = dki[K_RPM_LIMIT]
    if slots == 0 and limit == 0:
        return svc
    begin = now
    if limit:
        n = ds.n_starts[0]
        if n >= limit:
            oldest = ds.starts[n % limit]
            if oldest + dki[K_RPM_WINDOW] > begin:
                begin = oldest + dki[K_RPM_WINDOW]
    if slots:
        k = 0
        for i in range(1, slots):
            if ds.free[i] < ds.free[k]:
                k = i
        if ds.free[k] > begin:
            begin = ds.free[k]
        ds.free[k] = begin + svc
    if limit:
        n = ds.n_starts[0]
        ds.starts[n % limit] = begin
        ds.n_starts[0] = n + 1
    return begin + svc - now
