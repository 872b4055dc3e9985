"""Plug-in specs: ``name`` or ``name:key=value,key=value`` strings, and config dataclasses.

Every plug-in kind (strategy, policy, delay model) has a config dataclass; a spec string from
the command line becomes one with :func:`make_config`, which coerces each value to the field's
declared type and rejects unknown keys with the list of valid ones. Configs round-trip to JSON
(:func:`config_json`) so that the resolved configuration is saved with every result.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Mapping
from typing import Any

from cachesim.argcheck import shown
from cachesim.errors import ConfigError


def parse_spec(spec: str) -> tuple[str, dict[str, str]]:
    """``"queue:base=lognormal,slots=2"`` -> ``("queue", {"base": "lognormal", "slots": "2"})``."""
    name, _, rest = spec.partition(":")
    name = name.strip()
    params: dict[str, str] = {}
    if rest.strip():
        for part in _split_top(rest):
            key, eq, value = part.partition("=")
            if not eq or not key.strip():
                raise ConfigError(f"spec {spec!r}: expected key=value, got {part!r}")
            params[key.strip()] = value.strip()
    return name, params


def _split_top(s: str) -> list[str]:
    """Split on commas outside brackets, so that ``base=queue:(base=constant)`` stays whole."""
    out, depth, cur = [], 0, []
    for ch in s:
        if ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        if ch == "," and depth == 0:
            out.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    if cur:
        out.append("".join(cur))
    return [p for p in (x.strip() for x in out) if p]


def make_config(cls: type, params: Mapping[str, Any], *, what: str) -> Any:
    """Build the dataclass ``cls`` from ``params`` (strings are coerced to the field types)."""
    if not dataclasses.is_dataclass(cls):
        return cls
    fields, hints = _fields_and_hints(cls)
    if not params:
        try:
            return cls()
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{what}: {exc}") from None
    kwargs: dict[str, Any] = {}
    for key, value in params.items():
        if key not in fields:
            raise ConfigError(f"{what}: unknown option {key!r} (valid: {', '.join(sorted(fields)) or 'none'})")
        kwargs[key] = _coerce(value, hints.get(key, Any), f"{what} option {key!r}") if isinstance(value, str) else value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{what}: {exc}") from None


@functools.lru_cache(maxsize=256)
def _fields_and_hints(cls: type) -> tuple[dict[str, dataclasses.Field], dict[str, Any]]:
    """The init fields and resolved type hints of a config class (resolving them is slow)."""
    return {f.name: f for f in dataclasses.fields(cls) if f.init}, typing.get_type_hints(cls)


_NONE = {"none", "null"}
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}


def _coerce(value: str, hint: Any, what: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if type(None) in args and value.strip().lower() in _NONE:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, what)
            except ConfigError:
                continue
        raise ConfigError(f"{what}: cannot read {value!r} as {hint}")
    if hint is bool:
        v = value.strip().lower()
        if v in _TRUE:
            return True
        if v in _FALSE:
            return False
        raise ConfigError(f"{what}: expected a boolean (true/false); got {value!r}")
    if hint is int:
        try:
            return int(value)
        except ValueError:
            raise ConfigError(f"{what}: expected an integer; got {value!r}") from None
    if hint is float:
        try:
            return float(value)
        except ValueError:
            raise ConfigError(f"{what}: expected a number; got {value!r}") from None
    if origin is tuple:
        parts = [p for p in value.replace("|", ";").split(";") if p.strip()] if value.strip() else []
        item = args[0] if args else str
        return tuple(_coerce(p.strip(), item, what) for p in parts)
    if hint is str or hint is Any:
        return value
    raise ConfigError(f"{what}: cannot set a value of type {hint} from the command line")


def config_json(cfg: Any) -> Any:
    """A config dataclass as plain JSON values (nested configs and tuples included)."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: config_json(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, tuple | list):
        return [config_json(x) for x in cfg]
    if isinstance(cfg, dict):
        return {str(k): config_json(v) for k, v in sorted(cfg.items())}
    if callable(cfg):
        return getattr(cfg, "__qualname__", repr(cfg))
    return cfg


_RESOLVED: dict[tuple[int, int, str], Any] = {}


def resolve_config(registry: Any, spec: Any, overrides: Mapping[str, Any] | None = None) -> Any:
    """The config a spec names in ``registry`` (a :class:`cachesim.registry.Registry`): a spec
    string (``"name:key=value,..."``), or a config instance of a registered kind (returned as
    is, with ``overrides`` applied). Configs are frozen, so a spec string resolves once."""
    if isinstance(spec, str):
        key = (id(registry), registry.version, spec)
        if not overrides:
            hit = _RESOLVED.get(key)
            if hit is not None:
                return hit
        name, params = parse_spec(spec)
        cfg = make_config(registry.get(name), {**params, **(overrides or {})}, what=f"{registry.kind} {name!r}")
        if not overrides:
            _RESOLVED[key] = cfg
        return cfg
    kinds = registry.config_types()
    if not isinstance(spec, kinds):
        raise ConfigError(f"a {registry.kind} must be a spec string or a registered {registry.kind} config "
                          f"({', '.join(c.__name__ for c in kinds)}); got {shown(spec)}")
    return dataclasses.replace(spec, **overrides) if overrides else spec
