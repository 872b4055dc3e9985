"""BabyAI in words: plan texts for the bot's subgoals, the observation, and the planner prompt.

The bot is not an LLM, so the prompt is what an LLM planner in its place would be sent: the
task, the skills it can choose from, the mission, what the agent carries, the objects seen so
far, the current egocentric view and the last few plans with their outcomes. The view is
described in the style of BabyAI-Text (Carta et al., 2023, "Grounding Large Language Models in
Interactive Environments with Online Reinforcement Learning"): "a red ball 1 step left and 2
steps forward".

Token counts are estimated, not measured: no tokenizer vocabulary can be fetched at run time
here, and ``tiktoken`` downloads its BPE files on first use. :func:`estimate_tokens` applies
OpenAI's published rule of thumb that one token is about four characters of English text.

Imports ``minigrid``; only :mod:`cachesim.envs.babyai_run` imports this module.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from minigrid.core.constants import IDX_TO_COLOR, IDX_TO_OBJECT, STATE_TO_IDX
from minigrid.core.world_object import WorldObj
from minigrid.envs.babyai.core.verifier import ObjDesc

CHARS_PER_TOKEN = 4
"""OpenAI's rule of thumb for English text; see :func:`estimate_tokens`."""

SKILLS: tuple[str, ...] = (
    "go next to <object, door or cell>",
    "open <door>",
    "close <door>",
    "pick up <object>",
    "drop <object>",
    "explore (walk towards the nearest place you have not seen yet)",
)

_PREAMBLE = (
    "You are the high-level planner of an agent in a BabyAI grid world ({level}). The world is a "
    "grid of rooms joined by doors. A door can be open, closed or locked; a locked door opens only "
    "while the agent carries the key of the door's colour. The agent carries at most one object, "
    "sees a 7 x 7 square in front of it, and cannot see through walls or closed doors. A low-level "
    "controller executes your plan step by step; you are asked again when the plan ends.\n"
    "Skills you can choose from:\n"
)
_LOC = {"front": "in front of you", "behind": "behind you", "left": "on your left", "right": "on your right"}
_OPEN, _LOCKED = STATE_TO_IDX["open"], STATE_TO_IDX["locked"]


def estimate_tokens(text: str) -> int:
    """Estimated token count of ``text``: ``ceil(len(text) / 4)``, at least 1.

    The rule is OpenAI's published approximation for English prose. Our prompts hold many short
    words and digits, which real BPE tokenizers split more finely, so the estimate is more
    likely low than high; it is a documented assumption, not a measurement.
    """
    return max(1, math.ceil(len(text) / CHARS_PER_TOKEN))


def obj_name(obj: WorldObj, article: str = "the") -> str:
    """``the red ball``; a door names its state when it is not simply closed."""
    name = f"{article} {obj.color} {obj.type}"
    if obj.type == "door":
        if obj.is_locked:
            name = f"{article} locked {obj.color} door"
        elif obj.is_open:
            name = f"{article} open {obj.color} door"
    return name


def _plural(word: str) -> str:
    return word + ("es" if word.endswith(("x", "s")) else "s")


def seen_summary(objs: Sequence[WorldObj]) -> str:
    """Objects grouped by what they look like, in the order first seen: ``a red ball, 3 open
    green doors``."""
    counts: dict[str, int] = {}
    for o in objs:
        key = obj_name(o, "").strip()
        counts[key] = counts.get(key, 0) + 1
    return ", ".join(f"{'an' if k[0] in 'aeiou' else 'a'} {k}" if n == 1 else f"{n} {_plural(k)}"
                     for k, n in counts.items())


def desc_name(desc: ObjDesc) -> str:
    """The words of a mission's object description, as the mission says them (``a key``, ``the
    red ball on your left``), without re-matching the description against the world."""
    s = f"{desc.color} {desc.type or 'object'}" if desc.color else str(desc.type or "object")
    if desc.loc:
        s = f"{s} {_LOC.get(desc.loc, 'on your ' + str(desc.loc))}"
    return ("a " if len(desc.obj_set) != 1 else "the ") + s


def cell_name(grid: Any, pos: Sequence[int]) -> str:
    """What is at a grid position: an object by name, else ``the cell (x, y)``."""
    x, y = int(pos[0]), int(pos[1])
    obj = grid.get(x, y)
    if obj is not None and obj.type not in ("wall", "empty"):
        return f"{obj_name(obj)} at ({x}, {y})"
    return f"the cell ({x}, {y})"


def target_name(datum: Any, grid: Any) -> str:
    """The words for a ``GoNextTo`` datum: an object description, an object or a position."""
    if isinstance(datum, ObjDesc):
        return desc_name(datum)
    if isinstance(datum, WorldObj):
        return obj_name(datum)
    return cell_name(grid, datum)


def _steps(n: int, word: str) -> str:
    return f"{n} step{'s' if n != 1 else ''} {word}"


def _where(dx: int, fwd: int) -> str:
    parts = []
    if dx:
        parts.append(_steps(abs(dx), "right" if dx > 0 else "left"))
    if fwd:
        parts.append(_steps(fwd, "forward"))
    return " and ".join(parts) if parts else "here"


def describe_view(image: np.ndarray) -> list[str]:
    """The egocentric view (``obs["image"]``, agent at the bottom centre facing up) as phrases:
    every door and object with its place, and the nearest wall ahead, to the left and right."""
    width, height = image.shape[0], image.shape[1]
    ax, ay = width // 2, height - 1
    things: list[str] = []
    for j in range(height - 1, -1, -1):
        for i in range(width):
            if (i, j) == (ax, ay):
                continue
            kind = IDX_TO_OBJECT[int(image[i, j, 0])]
            if kind not in ("door", "key", "ball", "box"):
                continue
            color = IDX_TO_COLOR[int(image[i, j, 1])]
            if kind == "door":
                state = int(image[i, j, 2])
                state_word = "open" if state == _OPEN else "locked" if state == _LOCKED else "closed"
                things.append(f"{'an' if state == _OPEN else 'a'} {state_word} {color} door {_where(i - ax, ay - j)}")
                continue
            things.append(f"a {color} {kind} {_where(i - ax, ay - j)}")
    walls = []
    for name, di, dj in (("forward", 0, -1), ("left", -1, 0), ("right", 1, 0)):
        i, j, n = ax + di, ay + dj, 1
        while 0 <= i < width and 0 <= j < height:
            kind = IDX_TO_OBJECT[int(image[i, j, 0])]
            if kind == "wall":
                walls.append(f"a wall {_steps(n, name)}")
                break
            if kind != "empty":
                break
            i, j, n = i + di, j + dj, n + 1
    return walls + things


def render_prompt(*, level: str, mission: str, step: int, max_steps: int, carrying: WorldObj | None,
                  seen: Sequence[WorldObj], view: Sequence[str], history: Sequence[tuple[str, str]]) -> str:
    """The prompt an LLM planner would be sent at this decision.

    ``seen`` are the objects and doors seen so far, ``view`` the phrases of
    :func:`describe_view`, ``history`` the last plans as ``(plan text, outcome)``, oldest first.
    """
    lines = [_PREAMBLE.format(level=level) + "\n".join(f"- {s}" for s in SKILLS)]
    lines.append(f"Mission: {mission}")
    lines.append(f"Step {step} of at most {max_steps}.")
    lines.append(f"You carry {obj_name(carrying)}." if carrying is not None else "You carry nothing.")
    if seen:
        lines.append("Seen so far: " + seen_summary(seen) + ".")
    lines.append("You see " + ", ".join(view) + "." if view else "You see nothing but floor.")
    if history:
        lines.append("Your last plans:")
        lines.extend(f"{k}. {plan} ({outcome})" for k, (plan, outcome) in enumerate(history, 1))
    lines.append("Answer with the next plan only, as one skill with its target, on one line.")
    return "\n".join(lines)
