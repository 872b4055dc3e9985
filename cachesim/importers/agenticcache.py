"""The AgenticCache artifact's run folders (``shared/artifact/LOGS.md``), read into episodes.

Three agent families, one run folder each (LOGS.md section 0):

* ``coela`` (TDW-MAT): ``eval_result.json``, ``<ep>/result_episode.json``,
  ``<ep>/plan_sequence_agent_<id>.jsonl`` and ``LLM/token_usage_agent_<id>.txt``;
* ``combo`` (TDW-COOK, TDW-GAME): ``<ep>/result_episode.json``, ``<ep>/<agent>_trace.jsonl``
  and ``<task>/<lm_id>/<agent>_token_usage.jsonl`` (three text lines per call), with
  ``<agent>_chat.jsonl`` beside it to tell each call's episode and step;
* ``coherent`` (BEHAVIOR-1K): ``eval_result.json``, ``episode_<task>/agent_<class>_<id>.jsonl``,
  ``episode_<task>/timeline.jsonl``, ``oracle_<lm_id>_token.txt`` and
  ``<class>_<id>_<lm_id>_token.txt``.

Only the **baseline** (synchronous) runs log one record per decision, which a trace needs; the
parallel, speculative and agenticcache runs do not (LOGS.md 2.5, 3.1, 4.4), so their episodes are
refused with an error that says so. The token logs hold every episode of a run in run order, and
are split by episode with the exact counts of LOGS.md 2.10, 3.11 and 4.9. No call has a latency:
:func:`~cachesim.importers.model.assign_latencies` spreads each episode's measured wall time.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cachesim.errors import CachesimError, LogError
from cachesim.importers.logfiles import field, load_json, load_jsonl
from cachesim.importers.model import Call, Decision, Found, ImportedEpisode
from cachesim.trace.episode import Agent, EpisodeInfo, FieldSpec

FORMAT = "agenticcache"

_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def _safe(text: str) -> str:
    return _SAFE.sub("-", text).strip("-")


def _short_model(lm_id: str) -> str:
    """``gpt-5-2025-08-07`` -> ``gpt-5``: the artifact's dated ids name the trace's model."""
    return re.sub(r"-\d{4}-\d{2}-\d{2}$", "", lm_id)


def _episode_order(run: Path, episode_dirs: dict[str, Path], eval_name: str = "eval_result.json") -> tuple[list[str], str]:
    """Episode ids in run order: ``eval_result.json``'s ``episode_results`` order (LOGS.md 2.2,
    3.2, 4.2), else numeric order of the folders (and the assumption that says so)."""
    ev = run / eval_name
    if ev.is_file():
        results = field(ev, None, _obj(ev, load_json(ev)), "episode_results", dict)
        return [k for k in results if k in episode_dirs], ""
    ids = sorted(episode_dirs, key=lambda k: (not k.isdigit(), int(k) if k.isdigit() else 0, k))
    return ids, f"no {eval_name}: episodes taken in the numeric order of their folders"


def _obj(path: Path, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise LogError(str(path), 1, None, f"expected a JSON object; got {type(value).__name__}")
    return value


def _wall(path: Path, result: dict[str, Any], keys: tuple[str, ...]) -> tuple[float, str]:
    """The episode's wall time: the first of ``keys`` present (as ``reproduce_table2.py``'s
    ``get_episode_time`` reads it)."""
    for key in keys:
        if key in result:
            return float(field(path, None, result, key, (int, float))), key
    raise LogError(str(path), None, keys[0], f"missing (looked for {', '.join(keys)}): no episode wall time")


# -- token logs ------------------------------------------------------------------------------

_BLOCK_SEP = "=" * 80


def _int_after(path: Path, n: int, line: str, prefix: str) -> int:
    text = line[len(prefix):].strip()
    if not text.isdigit():
        raise LogError(str(path), n, prefix.rstrip(": "), f"expected a whole number; got {text!r}")
    return int(text)


def coela_token_blocks(path: Path) -> list[tuple[int, str, int, int]]:
    """``(line, model, input, output)`` per call of a CoELA ``token_usage_agent_*.txt`` (LOGS.md
    2.3); a block followed by ``INPUT PROMPT:`` is the ``--debug`` copy and is dropped, as are
    ``Start:`` and ``Warning1:`` lines."""
    lines = path.read_text(encoding="utf-8").splitlines()
    blocks: list[tuple[int, str, int, int]] = []
    cur: dict[str, Any] = {}
    skipping = False
    for n, line in enumerate(lines, 1):
        if skipping:
            if not line.startswith("LM:"):
                continue
            skipping = False
        if line.startswith("LM:"):
            cur = {"line": n, "model": line[3:].strip()}
        elif line.startswith("Input tokens:"):
            cur["in"] = _int_after(path, n, line, "Input tokens:")
        elif line.startswith("Output tokens:"):
            cur["out"] = _int_after(path, n, line, "Output tokens:")
        elif line.startswith("INPUT PROMPT:"):
            if blocks:
                blocks.pop()
            skipping = True
        elif line.strip() == _BLOCK_SEP:
            if "in" not in cur or "out" not in cur or "model" not in cur:
                missing = next(k for k, name in (("model", "LM"), ("in", "Input tokens"), ("out", "Output tokens"))
                               if k not in cur)
                raise LogError(str(path), n, {"model": "LM", "in": "Input tokens", "out": "Output tokens"}[missing],
                               "missing in the block that ends here")
            blocks.append((cur["line"], cur["model"], cur["in"], cur["out"]))
            cur = {}
    return blocks


def triplet_tokens(path: Path, prefix: str | None = None) -> list[tuple[int, int, int]]:
    """``(line, input, output)`` per call of a COMBO ``*_token_usage.jsonl`` (plain text, three
    lines a call, LOGS.md 3.3)."""
    out: list[tuple[int, int, int]] = []
    pending: tuple[int, int] | None = None
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if line.startswith("Input tokens:"):
            if pending is not None:
                raise LogError(str(path), n, "Output tokens", f"missing after the input line {pending[0]}")
            pending = (n, _int_after(path, n, line, "Input tokens:"))
        elif line.startswith("Output tokens:"):
            if pending is None:
                raise LogError(str(path), n, "Input tokens", "missing before this output line")
            out.append((pending[0], pending[1], _int_after(path, n, line, "Output tokens:")))
            pending = None
    if pending is not None:
        raise LogError(str(path), pending[0], "Output tokens", "missing after this input line")
    return out


_COHERENT_TOKEN = re.compile(r"^INPUT: (\d+), OUTPUT: (\d+)")


def coherent_tokens(path: Path) -> list[tuple[int, int, int]]:
    """``(line, input, output)`` per line ``INPUT: n, OUTPUT: n, TOTAL: n`` (LOGS.md 4.5)."""
    out = []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        m = _COHERENT_TOKEN.match(line)
        if m is None:
            raise LogError(str(path), n, "INPUT", f"expected 'INPUT: n, OUTPUT: n, TOTAL: n'; got {line[:60]!r}")
        out.append((n, int(m.group(1)), int(m.group(2))))
    return out


def _split(path: Path, items: list[Any], counts: list[int | None], eps: list[str]) -> list[list[Any] | LogError]:
    """``items`` (one run's calls in order) cut into one list per episode of ``counts``; after
    an episode whose count is unknown (its own log failed) the cut is lost, and so is every
    later episode of the run, with an error saying why."""
    out: list[list[Any] | LogError] = []
    pos = 0
    known = all(c is not None for c in counts)
    if known and sum(counts) != len(items):  # type: ignore[arg-type]
        err = LogError(str(path), None, None,
                       f"{len(items)} calls in the file, but the decision logs of its {len(eps)} episodes "
                       f"account for {sum(counts)}; the run may have been resumed or cut short, so the "  # type: ignore[arg-type]
                       "calls cannot be assigned to episodes")
        return [err] * len(counts)
    for i, c in enumerate(counts):
        if c is None:
            rest = LogError(str(path), None, None, f"calls of episode {eps[i]} cannot be counted (its decision "
                            "log failed), so the calls of it and of later episodes cannot be told apart")
            return out + [rest] * (len(counts) - i)
        out.append(items[pos:pos + c])
        pos += c
    return out


# -- CoELA / TDW-MAT -------------------------------------------------------------------------

COELA_TYPES = ("sendmessage", "putin", "gograsp_target", "gograsp_container", "transport", "explore",
               "goto", "wait", "unknown")
"""``classify_action_type``'s types (LOGS.md 2.5), used as the trace's plan types as they are."""

COELA_FIELDS = (
    FieldSpec("rooms_explored_all", "int", 2, "rooms marked fully explored"),
    FieldSpec("rooms_explored_part", "int", 2, "rooms marked partly explored"),
    FieldSpec("held_count", "int", 2, "objects in the agent's hands"),
    FieldSpec("container_held", "bool", 1, "a container is in hand"),
    FieldSpec("satisfied_count", "int", 2, "targets this agent counts as done"),
    FieldSpec("known_targets_count", "int", 2, "known, not yet handled targets"),
    FieldSpec("known_containers_count", "int", 2, "known containers"),
    FieldSpec("unexplored_rooms", "int", 2, "rooms neither fully nor partly explored"),
)
"""The plan_sequence fields the artifact's own cache generator reads (LOGS.md 2.8)."""


def _is_coela(d: Path) -> bool:
    llm = d / "LLM"
    return llm.is_dir() and any("token_usage_agent_" in p.name or "chat_raw_v2_" in p.name for p in llm.iterdir())


def _coela_decisions(ep_dir: Path, agent: str) -> tuple[list[Decision], list[tuple[int, int]], Path]:
    """One agent's decisions, and per decision ``(calls, frame)`` it made (LOGS.md 2.10: one for
    a menu, a second for a message)."""
    path = ep_dir / f"plan_sequence_agent_{agent}.jsonl"
    decisions: list[Decision] = []
    calls: list[tuple[int, int]] = []
    last = -1
    for n, rec in load_jsonl(path):
        frame = field(path, n, rec, "frame", int)
        if frame < last:
            raise LogError(str(path), n, "frame", f"{frame} is before the previous record's {last}")
        last = frame
        kind = field(path, n, rec, "selected_type", str)
        if kind not in COELA_TYPES:
            raise LogError(str(path), n, "selected_type", f"expected one of {COELA_TYPES}; got {kind!r}")
        avail = field(path, n, rec, "available_types", list, [])
        for t in avail:
            if t not in COELA_TYPES:
                raise LogError(str(path), n, "available_types", f"expected types of {COELA_TYPES}; got {t!r}")
        meta: dict[str, int | bool] = {}
        for f in COELA_FIELDS:
            v = field(path, n, rec, f.name, (int, type(None)), 0)
            meta[f.name] = bool(v) if f.type == "bool" else int(v or 0)
        n_menu = field(path, n, rec, "num_available", int, len(avail))
        decisions.append(Decision(agent, frame, frame, field(path, n, rec, "selected_plan", str), kind, meta,
                                  available=list(dict.fromkeys(avail)),
                                  productive=False if kind == "wait" else None))
        calls.append(((1 if n_menu > 0 else 0) + (1 if kind == "sendmessage" else 0), frame))
    return decisions, calls, path


def read_coela(run: Path, seconds_per_step: float | None) -> Found:
    """A CoELA (TDW-MAT) run folder, baseline layout (LOGS.md 2.1)."""
    base = run / "episodes" if (run / "episodes").is_dir() else run
    ep_dirs = {p.name: p for p in base.iterdir() if (p / "result_episode.json").is_file()}
    order, note = _episode_order(run, ep_dirs)
    llm = run / "LLM"
    token_files = {}
    for p in sorted(llm.iterdir()):
        m = re.search(r"(?:token_usage_agent_|chat_raw_v2_.*agent_)(\d+)(_.+)?\.(?:txt|json)$", p.name)
        if m:
            if m.group(2):
                return Found(str(run), "agenticcache-coela", "TDW-MAT (CoELA) speculative run", [
                    LogError(str(p), None, None, "per-model token files: a speculative run, which logs no "
                             "per-decision records (LOGS.md 2.5); only baseline runs can be imported")])
            token_files[m.group(1)] = p
    agents = sorted(token_files)
    sps = 0.1 if seconds_per_step is None else seconds_per_step
    blocks = {a: coela_token_blocks(token_files[a]) for a in agents}
    per_ep: dict[str, Any] = {}
    for ep in order:
        try:
            if not (ep_dirs[ep] / f"plan_sequence_agent_{agents[0]}.jsonl").is_file():
                raise LogError(str(ep_dirs[ep]), None, None, "no plan_sequence_agent_*.jsonl: not a baseline run "
                               "(parallel, speculative and agenticcache log no per-decision records, LOGS.md 2.5)")
            per_ep[ep] = {a: _coela_decisions(ep_dirs[ep], a) for a in agents}
        except CachesimError as exc:
            per_ep[ep] = exc
    cuts = {a: _split(token_files[a], blocks[a],
                      [None if isinstance(per_ep[e], CachesimError) else sum(k for k, _ in per_ep[e][a][1]) for e in order],
                      order) for a in agents}
    episodes: list[ImportedEpisode | CachesimError] = []
    for i, ep in enumerate(order):
        if isinstance(per_ep[ep], CachesimError):
            episodes.append(per_ep[ep])
            continue
        bad = next((cuts[a][i] for a in agents if isinstance(cuts[a][i], CachesimError)), None)
        if bad is not None:
            episodes.append(bad)
            continue
        try:
            episodes.append(_coela_episode(run, ep, ep_dirs[ep], per_ep[ep], {a: cuts[a][i] for a in agents},
                                           sps, seconds_per_step is None, note))
        except CachesimError as exc:
            episodes.append(exc)
    return Found(str(run), "agenticcache-coela", f"TDW-MAT (CoELA) baseline run, agents {', '.join(agents)}, "
                 f"{len(order)} episodes", episodes)


def _coela_episode(run: Path, ep: str, ep_dir: Path, per_agent: dict[str, Any], blocks: dict[str, list[Any]],
                   sps: float, sps_assumed: bool, note: str) -> ImportedEpisode:
    rpath = ep_dir / "result_episode.json"
    result = _obj(rpath, load_json(rpath))
    finish = field(rpath, None, result, "finish", int)
    total = field(rpath, None, result, "total", int)
    wall, wall_key = _wall(rpath, result, ("time_elapsed", "elapsed_times", "time"))
    budget = 6000 if total == 30 else 3000
    last = max((d.step for a in per_agent for d in per_agent[a][0]), default=0)
    if last > budget:
        raise LogError(str(per_agent[next(iter(per_agent))][2]), None, "frame",
                       f"frame {last} is beyond the {budget}-frame budget of a {total}-target episode")
    done = finish >= total
    end = last if done else budget
    decisions: list[Decision] = []
    calls: list[tuple[int, int, Call]] = []
    models = set()
    for ai, a in enumerate(per_agent):
        decs, ncalls, _ = per_agent[a]
        it = iter(blocks[a])
        for k, d in enumerate(decs):
            d.end_step = decs[k + 1].step if k + 1 < len(decs) else end
            if k + 1 == len(decs) and not done:
                d.outcome = "canceled"
            for j in range(ncalls[k][0]):
                _, model, tin, tout = next(it)
                models.add(model)
                purpose = "message" if j == 1 else "plan"
                calls.append((d.step, 2 * ai + j, Call(a, d.step, tin, tout, model, d.plan, d.plan_type, k, purpose)))
        decisions.extend(decs)
    calls.sort(key=lambda t: (t[0], t[1]))
    model = _short_model(sorted(models)[0]) if models else _short_model(run.parent.name.removeprefix("LMs-"))
    assumptions = [a for a in (note,) if a] + [
        "decision step = the simulator frame (plan_sequence 'frame'); a plan ends where the agent's next begins",
        "plan outcome is not logged: every plan completed, the last one canceled when the episode ran out of frames; "
        "'wait' plans not productive",
        f"episode end_step: {'the last decision frame (all targets delivered)' if done else f'the {budget}-frame budget'}",
        "calls: one per decision with a menu plus one 'message' call per sendmessage (LOGS.md 2.10), in frame order, "
        "agent 0 before agent 1",
        "metadata fields absent from a record taken as 0 (as generate_2gram_v4.py does)",
    ]
    if sps_assumed:
        assumptions.append(f"seconds_per_step {sps:g} (not logged; --seconds-per-step sets it)")
    info = EpisodeInfo(
        benchmark="tdw-mat", episode_id=_safe(f"tdw-mat-{model}-{run.parent.parent.name}-{run.name}-e{ep}"),
        planner_model=model, agents=tuple(Agent(a, "agent") for a in per_agent), step_budget=budget,
        seconds_per_step=sps, plan_types=COELA_TYPES, metadata_fields=COELA_FIELDS, success=done,
        subgoals_done=min(finish, total), subgoals_total=total, success_rule="fraction", end_step=end,
        loop_model="coela", provenance={"source": str(run), "episode": ep})
    return ImportedEpisode(info, decisions, [c for _, _, c in calls],
                           [str(rpath), *(str(per_agent[a][2]) for a in per_agent)], "agenticcache-coela",
                           wall_s=wall, wall_from=(str(rpath), wall_key), assumptions=assumptions)


# -- COMBO / TDW-COOK and TDW-GAME -----------------------------------------------------------

_COOK_RULES = (
    (r"pick up the \S+ from the private region", "pick_from_private_region"),
    (r"pick up the \S+ from the cutting board", "pick_from_cutting_board"),
    (r"cut the \S+", "cut"),
    (r"place the \S+ onto the plate", "place_on_plate"),
    (r"place the \S+ onto the cutting board", "place_on_cutting_board"),
    (r"place the \S+ onto the .+ corner of the private region", "place_in_private_region"),
    (r"wait", "wait"),
)
_GAME_RULES = (
    (r"pick up .+ from the private region .+", "pick_from_private_region"),
    (r"pick up .+ from the left border of the reachable region", "pick_from_left_border"),
    (r"pick up .+ from the right border of the reachable region", "pick_from_right_border"),
    (r"place .+ onto the .+ of the puzzle box", "place_in_puzzle"),
    (r"place .+ onto the left border of the reachable region", "place_on_left_border"),
    (r"place .+ onto the right border of the reachable region", "place_on_right_border"),
    (r"place .+ onto the private region .+", "place_in_private_region"),
    (r"wait", "wait"),
)
COMBO_RULES = {"cook": tuple((re.compile(p), t) for p, t in _COOK_RULES),
               "game": tuple((re.compile(p), t) for p, t in _GAME_RULES)}
"""Plan type from action text (LOGS.md 3.5's formats), by verb and place; the artifact's
relevance suffixes (``_my_next``, ``_to_cut``) are not derived."""

COMBO_FIELDS = {
    "cook": (FieldSpec("progress", "int", 2, "items this agent has put on its plate"),
             FieldSpec("holding", "bool", 1, "object_in_hand is not null")),
    "game": (FieldSpec("puzzle_completed", "int", 2, "pieces currently in place"),
             FieldSpec("puzzle_total", "int", 2, "pieces considered"),
             FieldSpec("holding", "bool", 1, "object_in_hand is not null")),
}


def _combo_type(task: str, text: str, path: Path, line: int, key: str) -> str:
    for rx, t in COMBO_RULES[task]:
        if rx.fullmatch(text):
            return t
        if rx.fullmatch(text.strip()):
            return t
    raise LogError(str(path), line, key, f"{text!r} is none of the {task} action formats (LOGS.md 3.5)")


def _combo_dirs(d: Path) -> tuple[str, list[Path]] | None:
    for task in ("cook", "game"):
        t = d / task
        if t.is_dir():
            lms = [p for p in sorted(t.iterdir()) if p.is_dir() and any(p.glob("*_token_usage.jsonl"))]
            if lms:
                return task, lms
    return None


_CHAT_ENTRY = re.compile(r"^(Base Prompt|Responses) Episode (\S+) #(\d+): ?$")


def combo_chat_entries(path: Path) -> list[tuple[int, str, int, bool]]:
    """``(line, episode, step tag, answered)`` per call of a COMBO ``*_chat.jsonl`` (LOGS.md 3.4):
    a prompt is answered if a ``Responses`` entry follows it, not if ``ERROR at OpenAI API call:``
    does (an errored call logs no tokens)."""
    out: list[tuple[int, str, int, bool]] = []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        m = _CHAT_ENTRY.match(line)
        if m and m.group(1) == "Base Prompt":
            out.append((n, m.group(2), int(m.group(3)), False))
        elif m and out and (out[-1][1], out[-1][2]) == (m.group(2), int(m.group(3))):
            out[-1] = (*out[-1][:3], True)
        elif m:
            raise LogError(str(path), n, "Responses", "a response without the prompt before it")
    return out


def read_combo(run: Path, seconds_per_step: float | None) -> Found:
    """A COMBO (TDW-COOK or TDW-GAME) run folder, baseline layout (LOGS.md 3.1)."""
    task, lms = _combo_dirs(run)  # type: ignore[misc]
    label = f"TDW-{task.upper()} (COMBO)"
    if len(lms) != 1:
        return Found(str(run), "agenticcache-combo", f"{label} run with {len(lms)} model folders", [
            LogError(str(run / task), None, None, f"token logs of {len(lms)} models ({', '.join(p.name for p in lms)}): "
                     "a speculative run, which logs no per-decision records; only baseline runs can be imported")])
    lm = lms[0]
    ep_dirs = {p.name: p for p in run.iterdir() if (p / "result_episode.json").is_file()}
    order, note = _episode_order(run, ep_dirs)
    agents = sorted(p.name.removesuffix("_token_usage.jsonl") for p in lm.glob("*_token_usage.jsonl"))
    sps = 5.0 if seconds_per_step is None else seconds_per_step
    per_ep: dict[str, Any] = {}
    for ep in order:
        try:
            per_ep[ep] = {a: _combo_records(task, ep_dirs[ep], a) for a in agents}
        except CachesimError as exc:
            per_ep[ep] = exc
    calls: dict[str, dict[tuple[str, int], tuple[int, int]] | list[Any] | CachesimError] = {}
    for a in agents:
        tpath, cpath = lm / f"{a}_token_usage.jsonl", lm / f"{a}_chat.jsonl"
        try:
            tokens = triplet_tokens(tpath)
            if cpath.is_file():
                answered = [(e, s) for _, e, s, ok in combo_chat_entries(cpath) if ok]
                if len(answered) != len(tokens):
                    raise LogError(str(tpath), None, None, f"{len(tokens)} calls, but {cpath.name} has "
                                   f"{len(answered)} answered prompts; cannot pair them")
                calls[a] = {k: (t[1], t[2]) for k, t in zip(answered, tokens, strict=True)}
            else:
                counts = [None if isinstance(per_ep[e], CachesimError) else len(per_ep[e][a][0]) for e in order]
                calls[a] = _split(tpath, tokens, counts, order)
        except CachesimError as exc:
            calls[a] = exc
    episodes: list[ImportedEpisode | CachesimError] = []
    for i, ep in enumerate(order):
        try:
            if isinstance(per_ep[ep], CachesimError):
                raise per_ep[ep]
            mine: dict[str, Any] = {}
            for a in agents:
                c = calls[a]
                if isinstance(c, CachesimError):
                    raise c
                if isinstance(c, dict):
                    mine[a] = {s: c[(e, s)] for (e, s) in c if e == ep}
                else:
                    if isinstance(c[i], CachesimError):
                        raise c[i]
                    mine[a] = {rec_step: t[1:] for rec_step, t in zip(per_ep[ep][a][1], c[i], strict=True)}
            episodes.append(_combo_episode(run, task, lm.name, ep, ep_dirs[ep], per_ep[ep], mine, sps,
                                           seconds_per_step is None, note))
        except CachesimError as exc:
            episodes.append(exc)
    return Found(str(run), "agenticcache-combo", f"{label} baseline run, model {lm.name}, agents "
                 f"{', '.join(agents)}, {len(order)} episodes", episodes)


def _combo_records(task: str, ep_dir: Path, agent: str) -> tuple[list[Decision], list[int], Path]:
    path = ep_dir / f"{agent}_trace.jsonl"
    if not path.is_file():
        raise LogError(str(path), None, None, "missing: not a baseline run (parallel, speculative and "
                       "agenticcache log no per-decision records, LOGS.md 3.1)")
    decisions: list[Decision] = []
    steps: list[int] = []
    for n, rec in load_jsonl(path):
        step = field(path, n, rec, "step", int)
        if step < 1 or (steps and step <= steps[-1]):
            raise LogError(str(path), n, "step", f"expected a 1-based step after {steps[-1] if steps else 0}; got {step}")
        text = field(path, n, rec, "selected_action", str)
        kind = _combo_type(task, text, path, n, "selected_action")
        avail = [_combo_type(task, t, path, n, "available_actions") for t in field(path, n, rec, "available_actions", list, [])]
        hand = field(path, n, rec, "object_in_hand", (str, int, type(None)), None)
        if task == "cook":
            meta: dict[str, int | bool] = {"progress": int(field(path, n, rec, "progress", (int, type(None)), 0) or 0)}
        else:
            meta = {k: int(field(path, n, rec, k, (int, type(None)), 0) or 0) for k in ("puzzle_completed", "puzzle_total")}
        meta["holding"] = hand is not None
        if decisions and field(path, n, rec, "prev_action_success", bool, True) is False:
            decisions[-1].outcome, decisions[-1].productive = "failed", False
        decisions.append(Decision(agent, step - 1, step, text, kind, meta, available=list(dict.fromkeys(avail)),
                                  productive=False if kind == "wait" else None))
        steps.append(step)
    return decisions, steps, path


def _combo_episode(run: Path, task: str, lm: str, ep: str, ep_dir: Path, per_agent: dict[str, Any],
                   calls: dict[str, dict[int, tuple[int, int]]], sps: float, sps_assumed: bool,
                   note: str) -> ImportedEpisode:
    rpath = ep_dir / "result_episode.json"
    result = _obj(rpath, load_json(rpath))
    success = field(rpath, None, result, "success", bool, False)
    steps = field(rpath, None, result, "steps", int)
    wall, wall_key = _wall(rpath, result, ("time",))
    model = _short_model(lm)
    out: list[tuple[int, int, Call]] = []
    decisions: list[Decision] = []
    no_call = 0
    for ai, a in enumerate(per_agent):
        decs, rec_steps, path = per_agent[a]
        if rec_steps and rec_steps[-1] > steps:
            raise LogError(str(path), None, "step", f"step {rec_steps[-1]} is beyond the episode's {steps} steps ({rpath.name})")
        for k, (d, s) in enumerate(zip(decs, rec_steps, strict=True)):
            if s in calls[a]:
                tin, tout = calls[a][s]
                out.append((d.step, ai, Call(a, d.step, tin, tout, lm, d.plan, d.plan_type, k)))
            else:
                no_call += 1
        decisions.extend(decs)
    out.sort(key=lambda t: (t[0], t[1]))
    budget = max(60, steps)
    assumptions = [a for a in (note,) if a] + [
        "plan type derived from the action text by verb and place (relevance suffixes not derived)",
        "decision at step-1 of its 1-based trace step, ending one step later; failed when the next record's "
        "prev_action_success is false; 'wait' plans not productive",
        "calls: one per decision (LOGS.md 3.11), in step order, agents in id order",
        "sub-goals: 1, done when 'success'",
    ]
    if no_call:
        assumptions.append(f"{no_call} decisions have no call (their call errored, per the chat log)")
    if budget > 60:
        assumptions.append(f"step budget raised from 60 to the {steps} steps the episode took")
    if sps_assumed:
        assumptions.append(f"seconds_per_step {sps:g} (not logged; --seconds-per-step sets it)")
    info = EpisodeInfo(
        benchmark=f"tdw-{task}", episode_id=_safe(f"tdw-{task}-{model}-{run.parent.parent.name}-{run.name}-e{ep}"),
        planner_model=model, agents=tuple(Agent(a, "chef" if task == "cook" else "player") for a in per_agent),
        step_budget=budget, seconds_per_step=sps, plan_types=tuple(dict.fromkeys(t for _, t in COMBO_RULES[task])),
        metadata_fields=COMBO_FIELDS[task], success=success, subgoals_done=int(success), subgoals_total=1,
        end_step=steps, loop_model="combo", provenance={"source": str(run), "episode": ep})
    return ImportedEpisode(info, decisions, [c for _, _, c in out],
                           [str(rpath), *(str(per_agent[a][2]) for a in per_agent)], "agenticcache-combo",
                           wall_s=wall, wall_from=(str(rpath), wall_key), assumptions=assumptions)


# -- COHERENT / BEHAVIOR-1K ------------------------------------------------------------------

COHERENT_TYPES = ("movetowards", "land_on", "takeoff_from", "open", "close", "grab", "putinto", "puton", "wait")
"""The ``[verb]`` of COHERENT's action texts (LOGS.md 4.4), as ``extract_action_type`` takes it."""

COHERENT_FIELDS = (
    FieldSpec("has_grabbed", "bool", 1, "grabbed_object is not null"),
    FieldSpec("unsatisfied", "int", 2, "goal predicates still open"),
    FieldSpec("menu", "int", 2, "num_available_actions"),
    FieldSpec("basket_items", "int", 2, "len(basket_contents) (quadrotor; 0 otherwise)"),
    FieldSpec("landed", "bool", 1, "state holds LAND (quadrotor; false otherwise)"),
)

_VERB = re.compile(r"^\[(\w+)\]")
_AGENT_FILE = re.compile(r"^agent_(.+)_(\d+)\.jsonl$")
_HELLO = re.compile(r"^Hello <([^>]+)>\((\d+)\)")


def _coherent_type(text: str, path: Path, line: int, key: str) -> str:
    m = _VERB.match(text)
    if m is None or m.group(1) not in COHERENT_TYPES:
        raise LogError(str(path), line, key, f"{text!r} does not start with one of the verbs {COHERENT_TYPES}")
    return m.group(1)


def _is_coherent(d: Path) -> bool:
    return (d / "eval_result.json").is_file() and any(d.glob("oracle_*_token.txt"))


def read_coherent(run: Path, seconds_per_step: float | None) -> Found:
    """A COHERENT (BEHAVIOR-1K) env folder, baseline layout (LOGS.md 4.1)."""
    ev = run / "eval_result.json"
    evr = _obj(ev, load_json(ev))
    results = field(ev, None, evr, "episode_results", dict)
    oracle_files = sorted(run.glob("oracle_*_token.txt"))
    lm = field(ev, None, evr, "model", str, oracle_files[0].name[len("oracle_"):-len("_token.txt")])
    ep_dirs = {p.name.removeprefix("episode_"): p for p in run.glob("episode_*") if p.is_dir()}
    order = [k for k in results if k in ep_dirs]
    sps = 1.0 if seconds_per_step is None else seconds_per_step
    if any(run.glob("*_gpt-5-nano_token.txt")) and "nano" not in lm:
        return Found(str(run), "agenticcache-coherent", "BEHAVIOR-1K (COHERENT) speculative run", [
            LogError(str(run), None, None, "gpt-5-nano draft token files: a speculative run, which logs no "
                     "per-decision metadata (LOGS.md 4.4); only baseline runs can be imported")])
    agents: dict[str, str] = {}
    for d in ep_dirs.values():
        for p in d.glob("agent_*.jsonl"):
            m = _AGENT_FILE.match(p.name)
            if m:
                agents[f"{m.group(1)}_{m.group(2)}"] = m.group(1)
    ids = sorted(agents)
    per_ep: dict[str, Any] = {}
    for ep in order:
        try:
            per_ep[ep] = _coherent_records(ev, results, ep, ep_dirs[ep], ids)
        except CachesimError as exc:
            per_ep[ep] = exc

    def counts(fn: Callable[[Any], int]) -> list[int | None]:
        return [None if isinstance(per_ep[e], CachesimError) else fn(per_ep[e]) for e in order]

    oracle_path = run / f"oracle_{lm}_token.txt"
    cuts: dict[str, list[Any]] = {}
    for who, path, fn in [("oracle", oracle_path, lambda r: r["oracle_count"]), *(
            (a, run / f"{agents[a].replace('_', ' ')}_{a.rsplit('_', 1)[1]}_{lm}_token.txt",
             lambda r, a=a: len(r["decisions"][a])) for a in ids)]:
        try:
            tokens = coherent_tokens(path) if path.is_file() else []
            if not path.is_file() and any(c for c in counts(fn)):
                raise LogError(str(path), None, None, "missing")
            cuts[who] = _split(path, tokens, counts(fn), order)
        except CachesimError as exc:
            cuts[who] = [exc] * len(order)
    episodes: list[ImportedEpisode | CachesimError] = []
    for i, ep in enumerate(order):
        try:
            if isinstance(per_ep[ep], CachesimError):
                raise per_ep[ep]
            for who in cuts:
                if isinstance(cuts[who][i], CachesimError):
                    raise cuts[who][i]
            episodes.append(_coherent_episode(run, lm, ep, per_ep[ep], {w: cuts[w][i] for w in cuts}, agents,
                                              sps, seconds_per_step is None))
        except CachesimError as exc:
            episodes.append(exc)
    return Found(str(run), "agenticcache-coherent", f"BEHAVIOR-1K (COHERENT) baseline env run {run.name}, "
                 f"model {lm}, agents {', '.join(ids)}, {len(order)} episodes", episodes)


def _coherent_records(ev: Path, results: dict[str, Any], ep: str, ep_dir: Path, ids: list[str]) -> dict[str, Any]:
    res = results[ep]
    if not isinstance(res, dict):
        raise LogError(str(ev), None, f"episode_results.{ep}", "expected an object")
    if "oracle_count" not in res:
        raise LogError(str(ev), None, f"episode_results.{ep}.oracle_count",
                       "missing: an agenticcache run (LOGS.md 4.2), which cannot be split by episode; "
                       "only baseline runs can be imported")
    out: dict[str, Any] = {
        "oracle_count": field(ev, None, res, "oracle_count", int), "steps": field(ev, None, res, "steps", int),
        "success": field(ev, None, res, "success", bool), "time": field(ev, None, res, "time", (int, float)),
        "gt": field(ev, None, res, "gt_steps", (list, int), 0), "decisions": {}, "files": [str(ev)], "chosen": {},
    }
    for a in ids:
        cls, node = a.rsplit("_", 1)
        path = ep_dir / f"agent_{cls}_{node}.jsonl"
        decs: list[Decision] = []
        for n, rec in (load_jsonl(path) if path.is_file() else []):
            if "available_actions" not in rec:
                raise LogError(str(path), n, "available_actions", "missing: a parallel or speculative run (LOGS.md "
                               "4.4), which logs no metadata; only baseline runs can be imported")
            step = field(path, n, rec, "step", int)
            if decs and step < decs[-1].end_step:
                raise LogError(str(path), n, "step", f"{step} is before the previous record's step")
            text = field(path, n, rec, "action", str)
            kind = _coherent_type(text, path, n, "action")
            avail = [_coherent_type(t, path, n, "available_actions") for t in field(path, n, rec, "available_actions", list)]
            meta = {"has_grabbed": field(path, n, rec, "grabbed_object", (str, int, type(None)), None) is not None,
                    "unsatisfied": len(field(path, n, rec, "unsatisfied", (dict, type(None)), None) or {}),
                    "menu": field(path, n, rec, "num_available_actions", int, len(avail)),
                    "basket_items": len(field(path, n, rec, "basket_contents", (list, type(None)), None) or []),
                    "landed": any("LAND" in str(s) for s in field(path, n, rec, "state", (list, type(None)), None) or [])}
            decs.append(Decision(a, step, step + 1, text, kind, meta, available=list(dict.fromkeys(avail)),
                                 productive=False if kind == "wait" else None))
            out["chosen"].setdefault(step, []).append(a)
        out["decisions"][a] = decs
        if path.is_file():
            out["files"].append(str(path))
    tl = ep_dir / "timeline.jsonl"
    if tl.is_file():
        out["files"].append(str(tl))
        for n, rec in load_jsonl(tl):
            sub = field(tl, n, rec, "subgoal", (str, type(None)), None)
            m = _HELLO.match(sub or "")
            step = field(tl, n, rec, "step", int) - 1
            if m and step not in out["chosen"]:
                a = f"{m.group(1).replace(' ', '_')}_{m.group(2)}"
                if a not in ids:
                    raise LogError(str(tl), n, "subgoal", f"addresses {a!r}, which has no agent file")
                out["chosen"][step] = [a]
    for k in range(out["oracle_count"]):
        if len(out["chosen"].get(k, [])) != 1:
            why = "no agent record and no timeline subgoal" if k not in out["chosen"] else "several agent records"
            raise LogError(str(ep_dir), None, "step", f"oracle call {k}: {why} names the agent it addressed")
    return out


def _coherent_episode(run: Path, lm: str, ep: str, rec: dict[str, Any], tokens: dict[str, list[Any]],
                      roles: dict[str, str], sps: float, sps_assumed: bool) -> ImportedEpisode:
    model = _short_model(lm)
    idx = {a: {d.step: k for k, d in enumerate(decs)} for a, decs in rec["decisions"].items()}
    out: list[tuple[int, int, Call]] = []
    for k, (_, tin, tout) in enumerate(tokens["oracle"]):
        a = rec["chosen"][k][0]
        d = idx[a].get(k)
        plan = rec["decisions"][a][d].plan if d is not None else ""
        out.append((k, 0, Call(a, k, tin, tout, lm, plan, None if d is None else rec["decisions"][a][d].plan_type,
                               d, "oracle")))
    for a, decs in rec["decisions"].items():
        for k, (d, (_, tin, tout)) in enumerate(zip(decs, tokens[a], strict=True)):
            out.append((d.step, 1, Call(a, d.step, tin, tout, lm, d.plan, d.plan_type, k)))
    out.sort(key=lambda t: (t[0], t[1]))
    gt = rec["gt"][0] if isinstance(rec["gt"], list) and rec["gt"] else rec["gt"]
    end = max(rec["steps"], max((d.end_step for ds in rec["decisions"].values() for d in ds), default=0))
    budget = max(2 * int(gt or 0), end, 1)
    assumptions = [
        "plan type = the action's [verb]; a decision lasts one step; every action valid (LOGS.md 4.4); "
        "'wait' plans not productive",
        "calls: per step the oracle's call (on the addressed agent's channel, purpose oracle), then that agent's "
        "(LOGS.md 4.9); token files split by task with oracle_count and agent records, in eval_result order",
        f"step budget {budget}: 2 x gt_steps (oracle answers), or the steps taken if more",
        "sub-goals: 1, done when 'success'",
    ]
    if sps_assumed:
        assumptions.append(f"seconds_per_step {sps:g} (not logged; --seconds-per-step sets it)")
    info = EpisodeInfo(
        benchmark="behavior-1k", episode_id=_safe(f"behavior-1k-{model}-{run.parent.parent.name}-{run.name}-t{ep}"),
        planner_model=model, agents=tuple(Agent(a, roles[a]) for a in rec["decisions"]), step_budget=budget,
        seconds_per_step=sps, plan_types=COHERENT_TYPES, metadata_fields=COHERENT_FIELDS, success=rec["success"],
        subgoals_done=int(rec["success"]), subgoals_total=1, end_step=end, loop_model="coherent",
        provenance={"source": str(run), "episode": ep})
    decisions = [d for ds in rec["decisions"].values() for d in ds]
    return ImportedEpisode(info, decisions, [c for _, _, c in out], rec["files"], "agenticcache-coherent",
                           wall_s=float(rec["time"]), wall_from=(rec["files"][0], f"episode_results.{ep}.time"),
                           assumptions=assumptions)


# -- detection -------------------------------------------------------------------------------

def detect(d: Path) -> Callable[[Path, float | None], Found] | None:
    """The reader of run folder ``d``, or None if it is none of the three layouts."""
    if not d.is_dir():
        return None
    if _is_coela(d):
        return read_coela
    if _is_coherent(d):
        return read_coherent
    if _combo_dirs(d) is not None:
        return read_combo
    return None
