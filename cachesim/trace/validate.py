"""Check a trace file against the v1 format: container, schemas and the semantic rules.

Every problem is a :class:`Problem` (file, record, what is wrong); damaged files become
problems too, never exceptions. ``validate`` and the reader share one rule set,
:mod:`cachesim.trace.rules` (the episode record, the channels, and the rules over the decoded
messages: bounds, indices, steps, budget, plan types, metadata, totals, the 1.1 clock); what
this module adds is the shape of each message, checked message by message against its JSON
Schema so that every bad message is named (the reader's typed parse refuses the same ones, but
stops at the first), and JSON objects with a repeated key. A file ``validate`` accepts reads,
and a file it rejects is refused by every read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cachesim.errors import TraceError
from cachesim.trace import rules
from cachesim.trace import schema as S
from cachesim.trace.reader import check_version, episode_info, message_frames
from cachesim.trace.records import Contents, read_contents


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file: ``file: record: message``."""

    file: str
    record: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.record}: {self.message}"

    def to_json(self) -> dict[str, str]:
        return {"file": self.file, "record": self.record, "message": self.message}


def validate_file(path: str, *, max_problems: int = 100) -> list[Problem]:
    """All problems of one file (at most ``max_problems``, then a line saying how many more)."""
    problems: list[Problem] = []
    try:
        contents = read_contents(path)
    except TraceError as exc:
        return [Problem(path, exc.record or "file", exc.message)]
    _Checker(path, contents, problems).run()
    if len(problems) > max_problems:
        extra = len(problems) - max_problems
        problems = problems[:max_problems] + [Problem(path, "file", f"{extra} more problems not shown")]
    return problems


class _Checker:
    def __init__(self, path: str, contents: Contents, problems: list[Problem]) -> None:
        self.path = path
        self.c = contents
        self.problems = problems

    def add(self, record: str, message: str) -> None:
        self.problems.append(Problem(self.path, record, message))

    def run(self) -> None:
        rec_name = f"metadata {S.EPISODE_METADATA!r}"
        meta = self.c.metadata.get(S.EPISODE_METADATA)
        if meta is None:
            self.add(rec_name, "missing: this is not a cachesim episode trace")
            return
        try:
            check_version(self.path, meta.get("format_version", ""))
        except TraceError as exc:
            self.add(exc.record, exc.message)
            return
        try:
            episode = rules.loads_unique(meta.get("episode", ""))
        except ValueError as exc:
            self.add(rec_name, f"episode record is not valid JSON ({exc})")
            return
        errors = rules.record_shape_problems(episode)
        for e in errors:
            self.add(rec_name, e)
        if errors:
            return
        for e in rules.record_rule_problems(episode, meta.get("format_version", "")):
            self.add(rec_name, e)
        if not rules.names_unique(episode):
            return
        self.ep = episode
        self.agents = [a["id"] for a in episode["agents"]]
        self.fields = {f["name"]: f["type"] for f in episode["metadata_fields"]}
        messages = self.check_channels()
        try:
            info = episode_info(self.path, episode)
            frames = message_frames(info, {k: [(r, S.encode(m)) for r, _, m in v] for k, v in messages.items()})
        except (TraceError, ValueError) as exc:
            self.add("messages", str(exc))
            return
        where = {k: [label for _, label, _ in v] for k, v in messages.items()}
        for f in rules.message_problems(info, frames, [episode]):
            self.add(rec_name if f.row is None else where[f.kind][f.row], f.message)

    def check_channels(self) -> dict[str, list[tuple[int, str, dict[str, Any]]]]:
        """Check every channel and the shape of every message; returns the good messages by
        kind as ``(agent index of the channel, "topic #seq", message)``, in channel order."""
        out: dict[str, list[tuple[int, str, dict[str, Any]]]] = {k: [] for k in rules.KINDS}
        good: list[tuple[int, int, str, str, dict[str, Any]]] = []
        for ch in sorted(self.c.channels.values(), key=lambda ch: ch.id):
            problem = rules.channel_problem(self.agents, ch, self.c.schemas.get(ch.schema_id))
            if problem is not None:
                self.add(f"channel {ch.topic}", problem)
                continue
            kind = S.topic_kind(ch.topic)
            rank = self.agents.index(ch.topic.split("/", 2)[2]) if kind != "event" else 0
            for seq, blob in self.c.channel_messages(ch.id):
                where = f"{ch.topic} #{seq}"
                try:
                    msg = rules.loads_unique(blob)
                except (ValueError, UnicodeDecodeError) as exc:
                    self.add(where, f"message is not valid JSON ({exc})")
                    continue
                if (bad := rules.non_finite(msg)) is not None:
                    self.add(where, f"{bad}: must be a finite number")
                    continue
                errors = list(rules.schema_errors(rules.MESSAGE_VALIDATORS[kind], msg))
                if kind == "decision" and not errors:
                    errors = self.metadata_shape(msg["metadata"])
                for e in errors:
                    self.add(where, e)
                if not errors:
                    good.append((rules.KINDS.index(kind), rank, ch.topic, where, msg))
        # Channel order: by kind, then the agent's place in the record (as the reader reads them).
        for k, rank, _, where, msg in sorted(good, key=lambda g: (g[0], g[1])):
            out[rules.KINDS[k]].append((rank, where, msg))
        return out

    def metadata_shape(self, meta: dict[str, Any]) -> list[str]:
        """Metadata values of the declared types and no undeclared field (a missing one is a
        rule of :mod:`.rules`)."""
        out = []
        unknown = sorted(set(meta) - set(self.fields))
        if unknown:
            out.append(f"metadata has undeclared fields {unknown}")
        for name, value in meta.items():
            want = self.fields.get(name)
            if want == "bool" and not isinstance(value, bool) and value is not None:
                out.append(f"metadata {name!r} must be a boolean; got {value!r}")
            elif want == "int" and (isinstance(value, bool) or not isinstance(value, int)) and value is not None:
                out.append(f"metadata {name!r} must be an integer; got {value!r}")
            elif want == "int" and not -(2 ** 63) <= value < 2 ** 63:
                out.append(f"metadata {name!r} must fit in 64 bits; got {value!r}")
        return out
