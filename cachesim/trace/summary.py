"""What a trace holds, read from its summary section and episode record only (no message)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from cachesim.trace import schema as S
from cachesim.trace.episode import EpisodeInfo
from cachesim.trace.reader import decode_episode_record, episode_info
from cachesim.trace.records import read_summary


@dataclass(frozen=True)
class TraceSummary:
    """The episode record plus per-channel message counts and the time range."""

    path: str
    info: EpisodeInfo
    channels: dict[str, int]
    message_count: int
    chunk_count: int
    start_s: float
    end_s: float

    def decisions_per_agent(self) -> dict[str, int]:
        return {a: self.channels.get(S.DECISION_TOPIC.format(agent=a), 0) for a in self.info.agent_ids}

    def llm_calls_per_agent(self) -> dict[str, int]:
        return {a: self.channels.get(S.LLM_CALL_TOPIC.format(agent=a), 0) for a in self.info.agent_ids}

    def to_json(self) -> dict[str, Any]:
        t = self.info.totals
        return {
            "file": self.path,
            "episode": self.info.to_json(),
            "channels": dict(sorted(self.channels.items())),
            "message_count": self.message_count,
            "chunk_count": self.chunk_count,
            "time_range_s": [self.start_s, self.end_s],
            "decisions_per_agent": self.decisions_per_agent(),
            "llm_calls": sum(self.llm_calls_per_agent().values()),
            "input_tokens": t.get("input_tokens"),
            "output_tokens": t.get("output_tokens"),
        }


def summarize(path: str) -> TraceSummary:
    """Summarise one trace without reading its messages; raises TraceError on a bad file."""
    s = read_summary(path)
    info = episode_info(path, decode_episode_record(path, s.metadata))
    channels = {ch.topic: s.channel_message_counts.get(cid, 0) for cid, ch in s.channels.items()}
    return TraceSummary(path=path, info=info, channels=channels, message_count=s.message_count,
                        chunk_count=s.chunk_count, start_s=s.message_start_time / 1e9,
                        end_s=s.message_end_time / 1e9)
