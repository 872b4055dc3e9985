"""Bind the replay loop to one strategy, policy and delay model, and compile it.

The loop (:mod:`.loop`) and the plug-ins' hooks are plain functions that call each other by
name; the late-bound names ``S_*``, ``P_*``, ``D_*`` stand for the hooks of whichever plug-ins a
replay uses. :func:`kernel` copies every function reachable from the loop into a namespace of
its own where those names point at the chosen hooks (the same code objects, other globals),
then either compiles the copies with numba or leaves them as plain Python: one source, two ways
to run it. The compiled kernel is cached on disk by numba under a name that hashes the source of
every module it was built from, so it compiles once per install and per combination, and a
changed source compiles afresh.

Reference counting: see :func:`refcounted`; without it a replay of the bundled corpus ran
1.4 to 1.6 times slower in the kernel (sync, agenticcache; 2026-12-17).
"""

from __future__ import annotations

import hashlib
import importlib
import os
import sys
import types
from typing import Any

from numba.typed import List

LATE: dict[str, tuple[str, str]] = {
    "S_alloc": ("S", "alloc"), "S_begin": ("S", "begin"), "S_on_decision": ("S", "on_decision"),
    "S_on_answer": ("S", "on_answer"), "S_on_timer": ("S", "on_timer"), "S_on_plan_end": ("S", "on_plan_end"),
    "P_alloc": ("P", "alloc"), "P_context": ("P", "context"), "P_executed": ("P", "executed"),
    "P_predict": ("P", "predict"), "P_confirm": ("P", "confirm"), "P_correct": ("P", "correct"),
    "P_insert": ("P", "insert"), "P_size": ("P", "size"), "P_error": ("P", "error"),
    "D_alloc": ("D", "alloc"), "D_sample": ("D", "sample"),
}
"""Late-bound name -> (plug-in kind, hook name in its module)."""

ENGINE_MODULES = ("cachesim.engine.layout", "cachesim.draws", "cachesim.engine.heap", "cachesim.engine.loop",
                  "cachesim.engine.refs", "cachesim.episode_data")


def jit_disabled() -> bool:
    """Whether replays run as plain Python (``CACHESIM_JIT=0``, or numba's own
    ``NUMBA_DISABLE_JIT=1``)."""
    return os.environ.get("CACHESIM_JIT", "1") == "0" or os.environ.get("NUMBA_DISABLE_JIT", "0") == "1"


def refcounted(fn: types.FunctionType) -> bool:
    """Whether the plain function ``fn`` is compiled with reference counting. A module that
    declares ``REFCOUNTED`` (the names of its functions that allocate or keep arrays) has its
    other plain functions compiled without it (``_nrt=False``): they only read and write the
    job's arrays, which they borrow (:mod:`.borrow`), and skip an atomic increment and decrement
    per array read. A module without the declaration (a user's plug-in) is compiled with it.
    A function decorated with ``numba.njit`` keeps its own options (the policies mark their
    hooks ``_nrt=False`` that way). Every copy states its choice: numba would otherwise let a
    callee inherit its caller's."""
    names = sys.modules[fn.__module__].__dict__.get("REFCOUNTED")
    return names is None or fn.__name__ in names


def _is_dispatcher(v: Any) -> bool:
    return type(v).__module__.startswith("numba") and hasattr(v, "py_func")


class _Linker:
    def __init__(self, hooks: dict[str, types.ModuleType], compiled: bool, extra: dict[str, dict[str, Any]]) -> None:
        self.hooks = hooks
        self.compiled = compiled
        self.extra = extra
        self.spaces: dict[int, dict[str, Any]] = {}
        self.pending: list[tuple[dict[str, Any], dict[str, Any]]] = []
        self.copies: dict[int, Any] = {}
        self.modules: set[str] = set(ENGINE_MODULES) | {m.__name__ for m in hooks.values()}
        self.used: set[str] = set(self.modules)

    def linked(self, v: Any) -> bool:
        if _is_dispatcher(v):
            return True
        return isinstance(v, types.FunctionType) and getattr(v, "__module__", None) in self.modules

    def space(self, g: dict[str, Any]) -> dict[str, Any]:
        """The namespace standing for the module globals ``g`` (filled by :meth:`fill`)."""
        ns = self.spaces.get(id(g))
        if ns is None:
            ns = self.spaces[id(g)] = {}
            self.pending.append((g, ns))
        return ns

    def function(self, fn: Any) -> types.FunctionType:
        py = fn.py_func if _is_dispatcher(fn) else fn
        self.used.add(py.__module__)
        return types.FunctionType(py.__code__, self.space(py.__globals__), py.__name__, py.__defaults__,
                                  py.__closure__)

    def copy(self, fn: Any) -> Any:
        py = fn.py_func if _is_dispatcher(fn) else fn
        hit = self.copies.get(id(py))
        if hit is None:
            f = self.function(fn)
            if self.compiled:
                import numba

                opts = dict(getattr(fn, "targetoptions", {})) if _is_dispatcher(fn) else {}
                opts.pop("nopython", None)
                opts.setdefault("_nrt", _is_dispatcher(fn) or refcounted(py))
                f = numba.njit(**opts)(f)
            hit = self.copies[id(py)] = f
        return hit

    def fill(self) -> None:
        while self.pending:
            g, ns = self.pending.pop()
            ns.update(g)
            for name, v in g.items():
                if self.linked(v):
                    ns[name] = self.copy(v)
            for name, (kind, hook) in LATE.items():
                ns[name] = self.copy(getattr(self.hooks[kind], hook))
            ns.update(self.extra.get(g.get("__name__", ""), {}))


def _digest(modules: list[str]) -> str:
    import numba

    h = hashlib.sha256(f"{sys.version_info[:2]} {numba.__version__}".encode())
    for name in sorted(set(modules)):
        mod = sys.modules[name]
        path = getattr(mod, "__file__", None)
        h.update(name.encode())
        if path and os.path.exists(path):
            with open(path, "rb") as f:
                h.update(f.read())
    return h.hexdigest()[:16]


_KERNELS: dict[tuple, Any] = {}
_LISTS: dict[int, tuple[Any, Any]] = {}


def _new_list(item):  # pragma: no cover - compiled
    out = List()
    out.append(item)
    return out


def _append(lst, item):  # pragma: no cover - compiled
    lst.append(item)


def list_functions(fn: Any) -> tuple[Any, Any]:
    """``(new, append)``: the compiled functions that make (from its first item) and extend the
    typed list of calls the compiled kernel ``fn`` takes. Each kernel has its own, compiled and
    cached on disk under its name, so a plug-in's types in one kernel's list never enter the
    cache index another process loads."""
    return _LISTS[id(fn)]


def kernel(strategy: str, policy: str, delay: str, *, compiled: bool = True,
           extra: dict[str, dict[str, Any]] | None = None) -> Any:
    """``run_calls`` (:func:`cachesim.engine.loop.run_calls`, :func:`~cachesim.engine.loop.run_lanes`
    for a list of episodes) bound to the hook modules named
    ``strategy``, ``policy`` and ``delay``; compiled, or plain Python. ``extra`` sets more
    globals per module name in the copies (for instance a policy's Python scoring function, which
    only the plain-Python kernel can call)."""
    key = (strategy, policy, delay, compiled, repr(sorted((extra or {}).items(), key=lambda kv: kv[0])))
    hit = _KERNELS.get(key)
    if hit is not None:
        return hit
    hooks = {"S": importlib.import_module(strategy), "P": importlib.import_module(policy),
             "D": importlib.import_module(delay)}
    from cachesim.engine import borrow, loop, refs

    extra = dict(extra or {})
    if not compiled:
        extra[loop.__name__] = {**extra.get(loop.__name__, {}), "Job": loop.PyJob, **refs.PLAIN}
    linker = _Linker(hooks, compiled, extra)
    fn = linker.function(loop.run_calls)
    linker.fill()
    if compiled:
        import numba

        digest = _digest(sorted(linker.used | {__name__, borrow.__name__}))
        fn.__qualname__ = f"run_calls_{hooks['S'].__name__.rsplit('.', 1)[-1]}_{digest}"
        fn = numba.njit(cache=True)(fn)
        helpers = []
        for h in (_new_list, _append):
            copy = types.FunctionType(h.__code__, h.__globals__, h.__name__)
            copy.__qualname__ = f"{h.__name__.strip('_')}_{fn.__qualname__}"
            helpers.append(numba.njit(cache=True)(copy))
        _LISTS[id(fn)] = (helpers[0], helpers[1])
    _KERNELS[key] = fn
    return fn


def plain(module: str, extra: dict[str, Any] | None = None) -> types.SimpleNamespace:
    """The functions of ``module`` as plain Python (calls between them stay plain Python too),
    with ``extra`` globals set: a hook module run without compiling, for debugging and tests."""
    import numba

    mod = importlib.import_module(module)
    g = dict(mod.__dict__)
    out = types.SimpleNamespace()
    for name, v in mod.__dict__.items():
        if isinstance(v, numba.core.registry.CPUDispatcher) or (
                isinstance(v, types.FunctionType) and v.__module__ == module):
            py = v.py_func if hasattr(v, "py_func") else v
            g[name] = types.FunctionType(py.__code__, g, py.__name__, py.__defaults__, py.__closure__)
            setattr(out, name, g[name])
    g.update(extra or {})
    return out
