"""Argument checks at the Python API's boundary, in one place.

A wrong-typed argument to a public function, or a config dataclass built with a field of the
wrong type, is a :class:`~cachesim.errors.ConfigError` that names the argument and what it
expects (``"engine: expected an EngineConfig or None; got 'world' (str)"``), never a
``TypeError`` or ``AttributeError`` from deep inside. A leaf module like :mod:`cachesim.errors`
(it imports nothing else of ours), so that every layer, the trace layer included, can use it.
Checks are made where a value enters the API, never inside the compiled kernel.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import functools
import numbers
import os
import types
import typing
from collections.abc import Iterable
from typing import Any

from cachesim.errors import ConfigError

PATH = (str, os.PathLike)
"""What a file or folder argument may be."""


def shown(value: Any) -> str:
    """``value`` as a message shows it: its repr (cut at 80 characters) and its type."""
    r = repr(value)
    return f"{r if len(r) <= 80 else r[:77] + '...'} ({type(value).__name__})"


def _is(value: Any, kinds: type | tuple[type, ...]) -> bool:
    kinds = kinds if isinstance(kinds, tuple) else (kinds,)
    if isinstance(value, bool) and bool not in kinds:
        return False  # True is an int to Python, never a count or a path
    return isinstance(value, kinds)


def expect(name: str, value: Any, kinds: type | tuple[type, ...], expected: str) -> Any:
    """``value`` if it is one of ``kinds`` (a bool counts only where ``bool`` is listed), else a
    ConfigError ``"<name>: expected <expected>; got <value> (<type>)"``."""
    if not _is(value, kinds):
        raise ConfigError(f"{name}: expected {expected}; got {shown(value)}")
    return value


def expect_path(name: str, value: Any) -> Any:
    """A file or folder path (``str`` or ``os.PathLike``)."""
    return expect(name, value, PATH, "a path (str or os.PathLike)")


def expect_items(name: str, value: Any, kinds: type | tuple[type, ...], expected: str) -> list[Any]:
    """``value`` as a list, if it is an iterable (not a string or a mapping) whose every item is
    one of ``kinds``; the first item that is not is named by its position (``name[2]``)."""
    if isinstance(value, str | bytes | collections.abc.Mapping) or not isinstance(value, Iterable):
        raise ConfigError(f"{name}: expected a list of {expected}; got {shown(value)}")
    items = list(value)
    for k, item in enumerate(items):
        if not _is(item, kinds):
            expect(f"{name}[{k}]", item, kinds, expected)
    return items


def _hint_ok(value: Any, hint: Any) -> bool:
    """Whether ``value`` has the declared type ``hint`` (bool, int, float, str, ``X | None``,
    ``tuple[X, ...]``, ``Callable``, a class; anything else is not checked)."""
    if hint is Any:
        return True
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_hint_ok(value, arg) for arg in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is float:
        return _is(value, numbers.Real)
    if hint is int:
        return _is(value, numbers.Integral)
    if origin is tuple:
        args = typing.get_args(hint)
        item = args[0] if args and (len(args) == 2 and args[1] is Ellipsis) else Any
        return isinstance(value, tuple) and all(_hint_ok(x, item) for x in value)
    if origin is collections.abc.Callable or hint is collections.abc.Callable:
        return callable(value)
    if origin is not None:  # list[int], Mapping[str, X], Literal[...]: the container's type only
        return isinstance(value, origin) if isinstance(origin, type) else True
    if isinstance(hint, type):
        return isinstance(value, hint)
    return True


def _describe(hint: Any) -> str:
    if hint is type(None):
        return "None"
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(hint))
    if typing.get_origin(hint) is tuple:
        item = typing.get_args(hint)[0] if typing.get_args(hint) else Any
        return f"a tuple of {getattr(item, '__name__', item)}"
    if typing.get_origin(hint) is collections.abc.Callable:
        return "a function"
    names = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}
    return names.get(hint, getattr(hint, "__name__", str(hint)))


@functools.lru_cache(maxsize=256)
def _hints(cls: type) -> tuple[tuple[str, Any], ...]:
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # noqa: BLE001 - a plug-in's unresolvable annotation: its fields are not checked
        return ()
    return tuple((f.name, hints.get(f.name, Any)) for f in dataclasses.fields(cls) if f.init)


def check_fields(cfg: Any, what: str) -> None:
    """Every init field of the dataclass instance ``cfg`` against its declared type: a
    ConfigError ``"<what>: <field>: expected <type>; got <value> (<type>)"`` for the first that
    does not match."""
    for name, hint in _hints(type(cfg)):
        value = getattr(cfg, name)
        if not _hint_ok(value, hint):
            raise ConfigError(f"{what}: {name}: expected {_describe(hint)}; got {shown(value)}")


def checked_config(cls: type, what: str) -> type:
    """The config dataclass ``cls``, its fields checked by :func:`check_fields` each time one is
    built, before its own ``__post_init__`` (which may then compare them safely). Registries
    apply it to every config class they register."""
    if not dataclasses.is_dataclass(cls) or getattr(cls, "_fields_checked", None) is cls:
        return cls
    own = cls.__dict__.get("__post_init__")
    inherited = getattr(cls, "__post_init__", None)

    def __post_init__(self: Any) -> None:
        check_fields(self, what)
        if own is not None:
            own(self)
        elif inherited is not None:
            inherited(self)

    cls.__post_init__ = __post_init__
    cls._fields_checked = cls
    return cls
