"""A sweep file (TOML) as a validated list of trials, each with a stable id.

    [sweep]                         # optional
    name = "ablation"
    seeds = [0, 1]                  # default [0]
    target_model = ["gpt-5"]        # planner model queried; default: each trace's own
    stream = "auto"                 # decode episodes in batches instead of keeping them

    [[corpus]]                      # one corpus per table
    name = "tdw-mat"
    traces = ["../traces/tdw-mat/gpt-5/*.mcap"]   # files, globs, or folders (their *.mcap)
    prefill = ["../traces/tdw-mat/gpt-5/train"]   # warm start: training traces or prefill JSON

    [[corpus]]
    each = "../traces/*/*"          # one corpus per matching folder: DIR/*.mcap, prefill DIR/train

    [[strategy]]
    name = "agenticcache"
    updates = [false, true]         # a list or a range sweeps a knob; a scalar fixes it
    policy = { name = "agenticcache", order = { start = 1, stop = 3, step = 1 }, warm = true }

    [[delay]]
    name = "recorded"
    scale = { start = 0.25, stop = 4.0, num = 5, log = true }

    [engine]
    undo_steps = [0, 10]

Knob names are the fields of the plug-in's config dataclass (``docs/plugins.md``); values are
checked by the engine's own coercion (:mod:`.grid`). A policy table's ``warm`` says whether the
policy is warm-started from the corpus's prefill (default: when the corpus has one).

The trials are the product, per corpus, seed and target model, of every strategy table's knobs
(and its policy tables' knobs and ``warm``), every delay table's knobs and the engine's knobs.
A trial's id hashes its full resolved configuration (every option with its default filled in,
the content of its trace and prefill files, the price table and the cachesim version), so it
does not depend on the file's layout, and the same trial written two ways is run once.
Everything is validated before anything runs; an error names the file and the TOML key.
"""

from __future__ import annotations

import functools
import glob as globlib
import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cachesim.argcheck import expect, expect_path
from cachesim.delay import DELAYS
from cachesim.engine import EngineConfig
from cachesim.errors import CachesimError, ConfigError
from cachesim.llm_models import ModelPreset, get_model, user_models
from cachesim.model_files import preset_json
from cachesim.policies import POLICIES, WarmStart
from cachesim.pricing import PriceTable
from cachesim.seeds import check_seed
from cachesim.spec import config_json, make_config
from cachesim.strategies import STRATEGIES
from cachesim.sweep.grid import axis, field_hints, is_tuple_hint, spec_value
from cachesim.trace import TRAIN_DIR, trace_paths
from cachesim.trace.summary import summarize
from cachesim.version import __version__
from cachesim.warmstart import resolve_warm_start

TOP_KEYS = ("sweep", "corpus", "strategy", "delay", "engine")
SWEEP_KEYS = ("name", "seeds", "target_model", "stream", "max_trials")
MAX_TRIALS = 1_000_000
"""The most trials a sweep plans unless its ``[sweep] max_trials`` says more: counted before any is
built (planning 200,000 took 35 s and 1 GB; a grid of 24 million never finished)."""
CORPUS_KEYS = ("name", "traces", "prefill", "each")
ENGINE_FIXED = {"record_events": False}
"""Engine fields a sweep sets itself: it keeps per-episode metrics, never event logs."""

ID_LEN = 16
GLOB_CHARS = frozenset("*?[")


@dataclass(frozen=True)
class Corpus:
    """The evaluation traces of one corpus and its warm-start files (absolute paths), with
    the sha256 of their bytes."""

    name: str
    traces: tuple[str, ...]
    prefill: tuple[str, ...]
    fingerprint: str
    prefill_fingerprint: str | None
    n_bytes: int
    digests: tuple[str, ...] = ()
    """The sha256 of each trace file, in ``traces`` order (what ``fingerprint`` hashes): a
    worker checks the bytes it decodes against them, so a file replaced after planning can never
    give rows under the planned trial ids."""


@dataclass(frozen=True)
class Trial:
    """One configuration on one corpus: what a worker replays, and its result columns.

    ``config_text`` (canonical JSON) is what ``id`` hashes; ``config_id`` hashes it without the
    corpus, the seed and the prefill files (the same configuration on every corpus and seed). ``columns`` are
    ``(name, value, dtype)`` with dtype ``bool``, ``int``, ``float`` or ``str``.
    """

    id: str
    config_id: str
    corpus: str
    seed: int
    target_model: str | None
    strategy: Any
    policy: Any | None
    warm: bool
    delay: Any
    engine: EngineConfig
    config_text: str
    columns: tuple[tuple[str, Any, str], ...]

    @property
    def config(self) -> dict[str, Any]:
        """The resolved configuration the id hashes (the ``config`` column)."""
        return json.loads(self.config_text)

    @property
    def order(self) -> int:
        return int(getattr(self.policy, "order", 2))


@dataclass(frozen=True)
class SweepPlan:
    """A validated sweep: corpora, trials (corpus-major, in the file's order, duplicates
    dropped) and the warm starts the trials use, keyed by ``(corpus, order)``."""

    name: str
    source: str
    corpora: dict[str, Corpus]
    trials: tuple[Trial, ...]
    warm_starts: dict[tuple[str, int], WarmStart] = field(default_factory=dict)
    stream: bool | None = None
    duplicates: int = 0
    models: tuple[ModelPreset, ...] = ()
    """The models registered beyond the presets when the plan was made (``--model-file``): the
    workers register them too, and every trial's id hashes their numbers."""

    def trial_ids(self) -> list[str]:
        return [t.id for t in self.trials]


def load_sweep(path: str | os.PathLike[str]) -> SweepPlan:
    """Read and validate a sweep file; relative paths in it are relative to the file."""
    p = Path(expect_path("path", path))
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    return plan_from_dict(doc, base_dir=p.resolve().parent, source=str(p), default_name=p.stem)


def plan_from_dict(doc: Mapping[str, Any], *, base_dir: str | os.PathLike[str] = ".", source: str = "<sweep>",
                   default_name: str = "sweep") -> SweepPlan:
    """Validate a sweep given as the decoded TOML document."""
    expect("doc", doc, Mapping, "the sweep as a mapping (a decoded TOML document)")
    expect_path("base_dir", base_dir)
    try:
        return _Builder(doc, Path(base_dir).resolve(), default_name).build(source)
    except CachesimError as exc:
        raise ConfigError(f"{source}: {exc}") from None


# -- building ------------------------------------------------------------------------------------


@dataclass
class _Knobs:
    """The swept and fixed options of one plug-in table: ``combos`` are ``(params, config)``."""

    kind: str
    key: str
    name: str
    cls: type
    combos: list[tuple[dict[str, str], Any]]


class _Builder:
    def __init__(self, doc: Mapping[str, Any], base: Path, default_name: str) -> None:
        self.doc = doc
        self.base = base
        self.default_name = default_name

    def build(self, source: str) -> SweepPlan:
        doc = self.doc
        _check_keys(doc, TOP_KEYS, "top level")
        sweep = _table(doc.get("sweep", {}), "sweep")
        _check_keys(sweep, SWEEP_KEYS, "[sweep]")
        name = sweep.get("name", self.default_name)
        limit = sweep.get("max_trials", MAX_TRIALS)
        if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
            raise ConfigError(f"sweep.max_trials: expected an integer >= 1; got {limit!r}")
        self.limit = limit
        if not isinstance(name, str) or not name:
            raise ConfigError(f"sweep.name: expected a non-empty string; got {name!r}")
        seeds = [self._seed(v) for v in axis(sweep.get("seeds", 0), "sweep.seeds")]
        models = [self._model(v) for v in axis(sweep.get("target_model", "trace"), "sweep.target_model")]
        stream = sweep.get("stream", "auto")
        if stream not in (True, False, "auto"):
            raise ConfigError(f"sweep.stream: expected true, false or \"auto\"; got {stream!r}")

        if "corpus" not in doc:
            raise ConfigError("no [[corpus]] table: name the traces to replay")
        corpora: dict[str, Corpus] = {}
        for key, table in _tables(doc["corpus"], "corpus"):
            for c in self._corpora(table, key):
                if c.name in corpora:
                    raise ConfigError(f"{key}: corpus name {c.name!r} is used twice")
                corpora[c.name] = c

        if "strategy" not in doc:
            raise ConfigError("no [[strategy]] table: name at least one strategy")
        strategies = [self._strategy(t, k) for k, t in _tables(doc["strategy"], "strategy")]
        delays = [self._plugin("delay", DELAYS, t, k) for k, t in _tables(doc.get("delay", {"name": "recorded"}), "delay")]
        engines = self._engines(_table(doc.get("engine", {}), "engine"))

        per_corpus = (len(seeds) * len(models) * len(engines) * sum(len(d.combos) for d in delays)
                      * sum(len(k.combos) * (sum(len(w) * len(pk.combos) for pk, w in pols) if pols else 1)
                            for k, pols in strategies))
        if per_corpus * len(corpora) > self.limit:
            raise ConfigError(f"the sweep has {per_corpus * len(corpora):,} trials ({len(corpora)} corpora x "
                              f"{per_corpus:,}), more than sweep.max_trials = {self.limit:,}; narrow its grids, "
                              "or raise [sweep] max_trials if you mean it")

        warm_starts: dict[tuple[str, int], WarmStart] = {}
        prices = _json(PriceTable.default().to_json())
        user = user_models()
        models_json = _json({n: preset_json(m) for n, m in user.items()}) if user else None
        setups: dict[tuple[int, ...], _Setup] = {}
        trials: list[Trial] = []
        seen: set[str] = set()
        dup = 0
        for corpus in corpora.values():
            for seed, model in itertools.product(seeds, models):
                for s_cfg, (p_knobs, p_cfg, warm) in self._strategy_combos(strategies, corpus):
                    for d_cfg in (cfg for d in delays for _, cfg in d.combos):
                        for e_cfg in engines:
                            if warm:
                                self._warm(warm_starts, corpus, p_cfg, p_knobs)
                            skey = (id(s_cfg), id(p_cfg), warm, id(d_cfg), id(e_cfg), id(model))
                            setup = setups.get(skey)
                            if setup is None:
                                setup = setups[skey] = _setup(s_cfg, p_cfg, warm, d_cfg, e_cfg, model, prices, models_json)
                            t = _trial(corpus, seed, setup, s_cfg, p_cfg, warm, d_cfg, e_cfg, model)
                            if t.id in seen:
                                dup += 1
                                continue
                            seen.add(t.id)
                            trials.append(t)
        return SweepPlan(name=name, source=source, corpora=corpora, trials=tuple(trials), warm_starts=warm_starts,
                         stream=None if stream == "auto" else bool(stream), duplicates=dup,
                         models=tuple(user.values()))

    # ---- scalars --------------------------------------------------------------------------

    @staticmethod
    def _seed(v: Any) -> int:
        return check_seed(v, "sweep.seeds")

    @staticmethod
    def _model(v: Any) -> str | None:
        if not isinstance(v, str):
            raise ConfigError(f"sweep.target_model: expected model names; got {v!r}")
        if v == "trace":
            return None
        try:
            get_model(v)
        except ConfigError as exc:
            raise ConfigError(f"sweep.target_model: {exc}") from None
        return v

    # ---- corpora ---------------------------------------------------------------------------

    def _corpora(self, table: dict[str, Any], key: str) -> list[Corpus]:
        _check_keys(table, CORPUS_KEYS, f"[{key}]")
        if ("traces" in table) == ("each" in table):
            raise ConfigError(f"{key}: give either 'traces' (one corpus) or 'each' (one corpus per folder)")
        name = table.get("name")
        if name is not None and (not isinstance(name, str) or not name):
            raise ConfigError(f"{key}.name: expected a non-empty string; got {name!r}")
        if "traces" in table:
            traces = self._files(table["traces"], f"{key}.traces", folder_glob="*.mcap")
            prefill = self._files(table["prefill"], f"{key}.prefill", folder_glob=None) if "prefill" in table else []
            return [_corpus(name or key, traces, prefill, f"{key}.traces")]
        pattern = table["each"]
        if not isinstance(pattern, str):
            raise ConfigError(f"{key}.each: expected a glob of folders; got {pattern!r}")
        sub = table.get("prefill", TRAIN_DIR)
        if sub is not False and not isinstance(sub, str):
            raise ConfigError(f"{key}.prefill: with 'each', the name of each folder's warm-start subfolder "
                              f"(or false); got {sub!r}")
        full = self._path(pattern)
        root = _static_root(full)
        out = []
        for d in sorted(Path(x) for x in globlib.glob(str(full), recursive=True)):
            files = sorted(d.glob("*.mcap")) if d.is_dir() else []
            if not files:
                continue
            rel = d.relative_to(root).as_posix() if d != root else d.name
            pre = trace_paths(d / sub) if sub and (d / sub).is_dir() else []
            out.append(_corpus(f"{name}/{rel}" if name else rel, [str(f.resolve()) for f in files],
                               [str(f.resolve()) for f in pre], f"{key}.each"))
        if not out:
            raise ConfigError(f"{key}.each: {pattern!r} matches no folder holding *.mcap files (from {self.base})")
        return out

    def _path(self, s: str) -> Path:
        p = Path(os.path.expanduser(s))
        return p if p.is_absolute() else self.base / p

    def _files(self, raw: Any, key: str, *, folder_glob: str | None) -> list[str]:
        items = [raw] if isinstance(raw, str) else raw
        if not isinstance(items, list) or not all(isinstance(x, str) for x in items):
            raise ConfigError(f"{key}: expected a path or a list of paths; got {raw!r}")
        out: list[str] = []
        for item in items:
            p = self._path(item)
            if GLOB_CHARS & set(item):
                found = sorted(Path(x) for x in globlib.glob(str(p), recursive=True))
                found = [f for f in found if f.is_file()]
                if not found:
                    raise ConfigError(f"{key}: {item!r} matches no file (from {self.base})")
            elif p.is_dir():
                found = sorted(p.glob(folder_glob)) if folder_glob else trace_paths(p)
                found += sorted(p.glob("*.json")) if not folder_glob else []
                if not found:
                    raise ConfigError(f"{key}: folder {item!r} holds no {'*.mcap' if folder_glob else 'trace or prefill'} file")
            elif p.is_file():
                found = [p]
            else:
                raise ConfigError(f"{key}: {item!r} does not exist (from {self.base})")
            out.extend(str(f.resolve()) for f in found)
        return list(dict.fromkeys(out))

    def _warm(self, cache: dict[tuple[str, int], WarmStart], corpus: Corpus, p_cfg: Any, knobs: _Knobs) -> None:
        order = int(getattr(p_cfg, "order", 2))
        if (corpus.name, order) in cache:
            return
        try:
            cache[(corpus.name, order)] = resolve_warm_start(list(corpus.prefill), order)
        except CachesimError as exc:
            raise ConfigError(f"{knobs.key}: warm start of corpus {corpus.name!r} for order {order}: {exc}") from None

    # ---- plug-ins --------------------------------------------------------------------------

    def _plugin(self, kind: str, registry: Any, table: dict[str, Any], key: str,
                skip: tuple[str, ...] = ()) -> _Knobs:
        name = table.get("name")
        if not isinstance(name, str):
            raise ConfigError(f"{key}.name: expected the {kind} name as a string; got {name!r}")
        try:
            cls = registry.get(name)
        except ConfigError as exc:
            raise ConfigError(f"{key}.name: {exc}") from None
        what = f"{registry.kind} {name!r}"
        check = None

        def make(params: dict[str, str]) -> Any:
            cfg = make_config(cls, params, what=what)
            if check is not None:
                check(cfg)
            return cfg

        items = [(k, v) for k, v in table.items() if k != "name" and k not in skip]
        return _Knobs(kind, key, name, cls, _combos(field_hints(cls), items, key, what, make, self.limit))

    def _strategy(self, table: dict[str, Any], key: str) -> tuple[_Knobs, list[tuple[_Knobs, list[bool | None]]]]:
        knobs = self._plugin("strategy", STRATEGIES, table, key, skip=("policy",))
        uses_policy = bool(getattr(knobs.cls, "uses_policy", False))
        policies: list[tuple[_Knobs, list[bool | None]]] = []
        if "policy" in table and not uses_policy:
            raise ConfigError(f"{key}.policy: strategy {knobs.name!r} takes no policy")
        if uses_policy:
            default = getattr(knobs.cls, "default_policy", None)
            raw = table.get("policy", {"name": default} if default else None)
            if raw is None:
                raise ConfigError(f"{key}.policy: strategy {knobs.name!r} needs a policy table")
            for pk, pt in _tables(raw, f"{key}.policy"):
                pt = dict(pt)
                pt.setdefault("name", default)
                warm_raw = pt.pop("warm", None)
                warm: list[bool | None] = [None]
                if warm_raw is not None:
                    warm = axis(warm_raw, f"{pk}.warm")
                    if not all(isinstance(w, bool) for w in warm):
                        raise ConfigError(f"{pk}.warm: expected true, false or a list of them; got {warm_raw!r}")
                policies.append((self._plugin("policy", POLICIES, pt, pk), warm))
        return knobs, policies

    def _strategy_combos(self, strategies: list, corpus: Corpus) -> Iterator[tuple[Any, tuple[Any, Any, bool]]]:
        """``(strategy config, (policy knobs, policy config, warm))`` of every strategy table,
        for one corpus (``warm`` unset means: when the corpus has a prefill)."""
        for knobs, policies in strategies:
            for _, s_cfg in knobs.combos:
                if not policies:
                    yield s_cfg, (None, None, False)
                    continue
                for pknobs, warms in policies:
                    for w in warms:
                        if w and not corpus.prefill:
                            raise ConfigError(f"{pknobs.key}.warm: corpus {corpus.name!r} has no prefill "
                                              "(give the corpus a 'prefill' or set warm = false)")
                        warm = bool(corpus.prefill) if w is None else w
                        for _, p_cfg in pknobs.combos:
                            yield s_cfg, (pknobs, p_cfg, warm)

    def _engines(self, table: dict[str, Any]) -> list[EngineConfig]:
        hints = {k: v for k, v in field_hints(EngineConfig).items() if k not in ENGINE_FIXED}
        combos = _combos(hints, list(table.items()), "engine", "engine",
                         lambda params: make_config(EngineConfig, {**params, **ENGINE_FIXED}, what="engine"), self.limit)
        return [cfg for _, cfg in combos]


# -- trials --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Setup:
    """What a trial is without its corpus and seed: canonical JSON per top-level key, its
    digest (the ``config_id``) and its columns."""

    parts: dict[str, str]
    digest: str
    columns: tuple[tuple[str, Any, str], ...]


def _setup(s_cfg: Any, p_cfg: Any | None, warm: bool, d_cfg: Any, e_cfg: EngineConfig, model: str | None,
           prices: str, models: str | None = None) -> _Setup:
    """``models``: the JSON of the models registered beyond the presets, hashed only when there
    are any (a sweep of the presets keeps the ids it had)."""
    parts = {
        "cachesim_version": _json(__version__),
        "strategy": _json({"name": s_cfg.name, "options": _options(s_cfg)}),
        "policy": _json({"name": p_cfg.name, "options": _options(p_cfg)} if p_cfg is not None else None),
        "warm": _json(warm),
        "delay": _json({"name": d_cfg.name, "options": _options(d_cfg)}),
        "engine": _json(_options(e_cfg)),
        "target_model": _json(model),
        "prices": prices,
    }
    if models is not None:
        parts["models"] = models
    cols: list[tuple[str, Any, str]] = [("target_model", model, "str"), ("strategy", s_cfg.name, "str")]
    cols += _plugin_columns("strategy", s_cfg)
    if p_cfg is not None:
        cols.append(("policy", p_cfg.name, "str"))
        cols += _plugin_columns("policy", p_cfg)
    cols.append(("warm", warm, "bool"))
    cols.append(("delay", d_cfg.name, "str"))
    cols += _plugin_columns("delay", d_cfg)
    cols += _plugin_columns("engine", e_cfg)
    cols.append(("cachesim_version", __version__, "str"))
    return _Setup(parts, _sha(_canonical(parts)), tuple(cols))


def _trial(corpus: Corpus, seed: int, setup: _Setup, s_cfg: Any, p_cfg: Any | None, warm: bool, d_cfg: Any,
           e_cfg: EngineConfig, model: str | None) -> Trial:
    text = _canonical({**setup.parts, "corpus": _json({"name": corpus.name, "fingerprint": corpus.fingerprint}),
                       "prefill": _json(corpus.prefill_fingerprint if warm else None), "seed": _json(seed)})
    tid = _sha(text)
    cols = (("trial_id", tid, "str"), ("config_id", setup.digest, "str"), ("corpus", corpus.name, "str"),
            ("seed", seed, "int"), *setup.columns, ("config", text, "str"))
    return Trial(id=tid, config_id=setup.digest, corpus=corpus.name, seed=seed, target_model=model, strategy=s_cfg,
                 policy=p_cfg, warm=warm, delay=d_cfg, engine=e_cfg, config_text=text, columns=cols)


def _json(v: Any) -> str:
    return json.dumps(v, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _canonical(parts: Mapping[str, str]) -> str:
    """``json.dumps(..., sort_keys=True)`` of an object whose values are already JSON text."""
    return "{" + ",".join(f"{_json(k)}:{v}" for k, v in sorted(parts.items())) + "}"


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:ID_LEN]


def _options(cfg: Any) -> Any:
    try:
        return _options_cached(cfg)
    except TypeError:
        return config_json(cfg)


@functools.lru_cache(maxsize=4096)
def _options_cached(cfg: Any) -> Any:
    return config_json(cfg)


def _plugin_columns(kind: str, cfg: Any) -> tuple[tuple[str, Any, str], ...]:
    try:
        return _plugin_columns_cached(kind, cfg)
    except TypeError:
        return _plugin_columns_cached.__wrapped__(kind, cfg)


@functools.lru_cache(maxsize=4096)
def _plugin_columns_cached(kind: str, cfg: Any) -> tuple[tuple[str, Any, str], ...]:
    out = []
    for k, hint in field_hints(type(cfg)).items():
        out.append((f"{kind}.{k}", *_column_value(hint, config_json(getattr(cfg, k)))))
    return tuple(out)


def _column_value(hint: Any, v: Any) -> tuple[Any, str]:
    if is_tuple_hint(hint) or isinstance(v, list | dict):
        return (None if v is None else json.dumps(v, sort_keys=True)), "str"
    base = {bool: "bool", int: "int", float: "float", str: "str"}
    args = [a for a in getattr(hint, "__args__", (hint,)) if a is not type(None)]
    if len(args) == 1 and args[0] in base:
        kind = base[args[0]]
        return (float(v) if kind == "float" and v is not None else v), kind
    if v is None or isinstance(v, str):
        return v, "str"
    return v, base.get(type(v), "str")


def _corpus(name: str, traces: list[str], prefill: list[str], key: str) -> Corpus:
    """A corpus whose trace files are checked to be cachesim traces (their summary section and
    episode record, not their messages) and fingerprinted."""
    for p in traces:
        try:
            summarize(p)
        except CachesimError as exc:
            raise ConfigError(f"{key}: {exc}") from None
    fp, n, digests = _fingerprint(traces)
    pfp = _fingerprint(prefill)[0] if prefill else None
    return Corpus(name=name, traces=tuple(traces), prefill=tuple(prefill), fingerprint=fp, prefill_fingerprint=pfp,
                  n_bytes=n, digests=digests)


def _fingerprint(paths: list[str]) -> tuple[str, int, tuple[str, ...]]:
    """sha256 over the files' own sha256 digests, in order; their total size; and each
    file's digest (hex)."""
    outer = hashlib.sha256()
    total = 0
    digests = []
    for p in paths:
        h = hashlib.sha256()
        with open(p, "rb") as f:
            while chunk := f.read(1 << 20):
                h.update(chunk)
                total += len(chunk)
        outer.update(h.digest())
        digests.append(h.hexdigest())
    return outer.hexdigest(), total, tuple(digests)


# -- helpers -------------------------------------------------------------------------------------


def _combos(hints: Mapping[str, Any], items: list[tuple[str, Any]], key: str, what: str,
            make: Any, limit: int = MAX_TRIALS) -> list[tuple[dict[str, str], Any]]:
    """Every combination of one table's knob values, built with ``make(params)`` (refused, before
    any is built, when there are more than ``limit``).

    A value is blamed on its own key (``strategy[1].updates = 3``) when it fails both with the
    other knobs at their first values and alone (and not only for want of another knob, as a
    ``queue`` delay without ``slots``); a failure only in combination names the combination."""
    axes: list[tuple[str, list[tuple[Any, str]]]] = []
    for k, raw in items:
        if k not in hints:
            raise ConfigError(f"{key}.{k}: unknown option of {what} (valid: {', '.join(sorted(hints)) or 'none'})")
        vals = axis(raw, f"{key}.{k}", tuple_field=is_tuple_hint(hints[k]))
        axes.append((k, [(v, spec_value(v, f"{key}.{k}")) for v in vals]))
    n = math.prod(len(vals) for _, vals in axes)
    if n > limit:
        raise ConfigError(f"{key}: {n:,} combinations of its options, more than sweep.max_trials = {limit:,}; "
                          "narrow its grids, or raise [sweep] max_trials if you mean it")
    base = {k: vals[0][1] for k, vals in axes}
    table_err = _error(make, base)
    for k, vals in axes:
        for raw, sv in vals:
            err = _error(make, {**base, k: sv})
            if err is not None and err != table_err and _error(make, {k: sv}) is not None:
                raise ConfigError(f"{key}.{k} = {_toml(raw)}: {err}")
    if table_err is not None:
        for k, vals in axes:
            alone = _error(make, {k: vals[0][1]})
            if alone is not None and alone == table_err and alone != _error(make, {}):
                raise ConfigError(f"{key}.{k} = {_toml(vals[0][0])}: {alone}")
    out = []
    for picked in itertools.product(*(vals for _, vals in axes)):
        params = {k: sv for (k, _), (_, sv) in zip(axes, picked, strict=True)}
        out.append((params, _built(lambda params=params: make(params), key, params)))
    return out


def _error(make: Any, params: dict[str, str]) -> str | None:
    try:
        make(params)
    except CachesimError as exc:
        return str(exc)
    return None


def _built(fn: Any, key: str, params: Mapping[str, str]) -> Any:
    try:
        return fn()
    except CachesimError as exc:
        where = f"{key} ({', '.join(f'{k}={v}' for k, v in params.items())})" if params else key
        raise ConfigError(f"{where}: {exc}") from None


def _check_keys(table: Mapping[str, Any], allowed: tuple[str, ...], where: str) -> None:
    for k in table:
        if k not in allowed:
            raise ConfigError(f"{where}: unknown key {k!r} (valid: {', '.join(allowed)})")


def _table(v: Any, key: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ConfigError(f"{key}: expected a table; got {v!r}")
    return v


def _tables(v: Any, key: str) -> list[tuple[str, dict[str, Any]]]:
    """A table or an array of tables, with the TOML key of each (``strategy[1]``)."""
    if isinstance(v, dict):
        return [(key, v)]
    if isinstance(v, list) and v and all(isinstance(t, dict) for t in v):
        return [(f"{key}[{i}]", t) for i, t in enumerate(v)]
    raise ConfigError(f"{key}: expected a table or an array of tables; got {v!r}")


def _static_root(p: Path) -> Path:
    parts = []
    for part in p.parts:
        if GLOB_CHARS & set(part):
            break
        parts.append(part)
    return Path(*parts) if parts else Path(".")


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return json.dumps(v) if isinstance(v, str | list) else repr(v)
