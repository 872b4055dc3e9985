"""Round trips, the episode model and the writer's guarantees for the v1 trace format."""

from __future__ import annotations

import json
import math

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from tracefactory import decision, llm_call, make_info, write_raw, write_small

from cachesim.errors import TraceError, UnsupportedVersionError
from cachesim.trace import TraceWriter, read_episode, read_episodes
from cachesim.trace import schema as S
from cachesim.trace.episode import Agent, FieldSpec
from cachesim.trace.summary import summarize


def test_round_trip_small(tmp_path):
    ep = read_episode(write_small(tmp_path / "e.mcap"))
    assert ep.info.success is True and ep.info.subgoals_done == 3
    assert ep.info.totals == {"decisions": 5, "llm_calls": 5, "input_tokens": 100 * 5 + 0 + 1 + 2 + 0 + 1,
                              "output_tokens": 10 * 5 + 0 + 1 + 2 + 0 + 1, "events": 1}
    d = ep.decisions
    assert d["agent"].to_list() == ["alice"] * 3 + ["bob"] * 2
    assert d["step"].to_list() == [0, 10, 25, 0, 30]
    assert d["end_step"].to_list() == [10, 25, 40, 30, 60]
    assert d["plan_type_id"].to_list() == [0, 1, 2, 1, 2]
    assert d["meta.carrying"].to_list() == [False, False, True, False, False]
    assert d["available"][0].to_list() == ["explore", "go to", "grasp"]
    assert ep.metadata_array().tolist() == [[0, 0], [1, 0], [0, 1], [0, 0], [1, 0]]
    assert ep.llm_calls["decision"].to_list() == [0, 1, 2, 0, 1]
    assert ep.llm_calls["latency_s"].to_list() == [2.5, 3.5, 4.5, 2.5, 3.5]
    assert ep.events.row(0, named=True) == {"step": 20, "kind": "target_taken", "agent": "bob", "agent_idx": 1,
                                            "plan_type": "grasp", "detail": "alice took it"}
    assert ep.plan_type_sequence("alice") == ["explore", "go to", "grasp"]


def test_log_time_is_simulated_time_in_integer_ns(tmp_path):
    path = write_small(tmp_path / "e.mcap")
    with open(path, "rb") as f:
        times = sorted(m.log_time for _, _, m in make_reader(f).iter_messages())
    assert times[0] == 0 and times[-1] == 30 * 500_000_000  # step 30 x 0.5 s


def test_files_open_with_the_mcap_library(tmp_path):
    path = write_small(tmp_path / "e.mcap")
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = list(reader.iter_messages())
        meta = list(reader.iter_metadata())
    assert summary.statistics.message_count == 11 and summary.statistics.chunk_count >= 1
    assert all(ch.message_encoding == "json" for ch in summary.channels.values())
    assert all(sc.encoding == "jsonschema" for sc in summary.schemas.values())
    assert {m.topic for _, m, _ in [(s, c, m) for s, c, m in msgs]} >= {"/decisions/alice", "/llm_calls/bob", "/events"}
    for schema, _, message in msgs:
        json.loads(message.data)
        json.loads(schema.data)
    assert meta[0].name == S.EPISODE_METADATA


def _recompress(src, dst, compression):
    """``src`` rewritten by mcap's own writer with ``compression`` (same schemas, channels,
    messages and episode record)."""
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        w = Writer(out, compression=compression, chunk_size=512)
        w.start(profile=S.PROFILE, library="tests")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, m in reader.iter_messages(log_time_order=False):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(name=schema.name, encoding=schema.encoding, data=schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(topic=channel.topic, message_encoding=channel.message_encoding,
                                                          schema_id=schemas[schema.id])
            w.add_message(channel_id=channels[channel.id], log_time=m.log_time, data=m.data,
                          publish_time=m.publish_time, sequence=m.sequence)
        for meta in reader.iter_metadata():
            w.add_metadata(meta.name, meta.metadata)
        w.finish()
    return dst


@pytest.mark.filterwarnings("ignore::cachesim.errors.UncheckedTraceWarning")
def test_lz4_compressed_traces_read_like_zstd_ones(tmp_path):
    """mcap's own writer makes lz4 chunks (and no data-section CRC, so the chunk's own check
    is what finds the damage); the reader reads them to the same episode, and a corrupt one is
    an error naming the file and the chunk."""
    from mcap.writer import CompressionType

    src = write_small(tmp_path / "z.mcap")
    lz4 = _recompress(src, tmp_path / "l.mcap", CompressionType.LZ4)
    with open(lz4, "rb") as f:
        assert {c.compression for c in make_reader(f).get_summary().chunk_indexes} == {"lz4"}
    a, b = read_episode(src), read_episode(lz4)
    assert a.info == b.info
    for name in ("decisions", "llm_calls", "events"):
        assert getattr(a, name).equals(getattr(b, name)), name
    data = bytearray(lz4.read_bytes())
    at = data.index(b"lz4") + 3 + 8 + 4   # past the compression string and the records length: the LZ4 frame
    data[at:at + 4] = b"\0\0\0\0"
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    with pytest.raises(TraceError, match=r"bad\.mcap.*chunk at byte \d+.*lz4 data is corrupt"):
        read_episode(tmp_path / "bad.mcap")


def _doctor(path):
    """pymcap-cli doctor's JSON summary of ``path`` and its findings above info level."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    exe = shutil.which("pymcap-cli", path=str(Path(sys.executable).parent)) or shutil.which("pymcap-cli")
    if exe is None:
        pytest.skip("pymcap-cli is not installed (the test extra installs it)")
    proc = subprocess.run([exe, "doctor", "--format", "jsonl", str(path)], capture_output=True, text=True, timeout=120)
    lines = [json.loads(ln) for ln in proc.stdout.splitlines() if ln.startswith("{")]
    summary = next(x for x in lines if x["type"] == "summary")
    return summary, [x for x in lines if x["type"] == "finding" and x["severity"] != "info"]


def test_written_traces_pass_pymcap_cli_doctor(tmp_path):
    """The writer asks mcap only for the index groups a trace has (no attachment index)."""
    from cachesim.synth.generator import generate

    paths = [write_small(tmp_path / "small.mcap")]
    generate("tdw-mat", "gpt-5", 1, 0, tmp_path / "synth")
    paths += sorted((tmp_path / "synth").glob("*.mcap"))
    for p in paths:
        summary, bad = _doctor(p)
        assert bad == [] and summary["errors"] == 0 and summary["warnings"] == 0, (p, bad)


def test_summary_reads_counts_without_messages(tmp_path):
    s = summarize(str(write_small(tmp_path / "e.mcap")))
    assert s.decisions_per_agent() == {"alice": 3, "bob": 2}
    assert s.llm_calls_per_agent() == {"alice": 3, "bob": 2}
    assert s.channels["/events"] == 1 and s.message_count == 11
    assert (s.start_s, s.end_s) == (0.0, 15.0)


def test_unknown_major_version_is_refused(tmp_path):
    rec = make_info().to_json() | {"format_version": "2.0"}
    path = write_raw(tmp_path / "v2.mcap", rec, [])
    with pytest.raises(UnsupportedVersionError, match=r"version 2.0 is not supported: this cachesim reads 1.x"):
        read_episode(path)


def test_newer_minor_version_is_read(tmp_path):
    rec = make_info().to_json() | {"format_version": "1.7"}
    ep = read_episode(write_raw(tmp_path / "v17.mcap", rec, []))
    assert ep.info.format_version == "1.7" and ep.n_decisions == 0


def test_writer_leaves_no_file_when_the_loop_crashes(tmp_path):
    path = tmp_path / "e.mcap"
    with pytest.raises(RuntimeError), TraceWriter(path, make_info()) as w:
        w.decision("alice", step=0, end_step=3, plan="x", plan_type="explore", metadata={"held": 0, "carrying": False})
        raise RuntimeError("agent crashed")
    assert list(tmp_path.iterdir()) == []


def test_writer_keeps_the_old_file_until_the_new_one_is_complete(tmp_path):
    path = write_small(tmp_path / "e.mcap")
    before = path.read_bytes()
    with pytest.raises(RuntimeError), TraceWriter(path, make_info()):
        raise RuntimeError("crash")
    assert path.read_bytes() == before


def test_writer_refuses_what_the_format_forbids(tmp_path):
    with TraceWriter(tmp_path / "e.mcap", make_info()) as w:
        meta = {"held": 0, "carrying": False}
        with pytest.raises(TraceError, match="not in the episode's plan_types"):
            w.decision("alice", step=0, end_step=1, plan="x", plan_type="fly", metadata=meta)
        with pytest.raises(TraceError, match="unknown agent"):
            w.decision("carol", step=0, end_step=1, plan="x", plan_type="explore", metadata=meta)
        with pytest.raises(TraceError, match="end_step 1 < step 5"):
            w.decision("bob", step=5, end_step=1, plan="x", plan_type="explore", metadata=meta)
        with pytest.raises(TraceError, match="latency_s must be finite"):
            w.llm_call("bob", step=0, latency_s=math.nan, input_tokens=1, output_tokens=1, model="m", plan="x")
        with pytest.raises(TraceError, match="missing"):
            w.decision("alice", step=0, end_step=1, plan="x", plan_type="explore", metadata={"held": 1})


def test_finish_cancels_running_plans(tmp_path):
    with TraceWriter(tmp_path / "e.mcap", make_info()) as w:
        w.begin_plan("alice", step=7, plan="x", plan_type="explore", metadata={"held": 0, "carrying": False})
        w.finish(success=False, subgoals_done=0, end_step=42)
    d = read_episode(tmp_path / "e.mcap").decisions
    assert d.select("end_step", "outcome").row(0) == (42, "canceled")


def test_read_episodes_streams_a_directory_in_order(tmp_path):
    for k in (2, 0, 1):
        write_small(tmp_path / "sub" / f"e{k}.mcap", episode_id=f"ep{k}")
    ids = [e.info.episode_id for e in read_episodes(tmp_path)]
    assert ids == ["ep0", "ep1", "ep2"]
    with pytest.raises(TraceError, match="no such file"):
        list(read_episodes([tmp_path / "missing.mcap"]))


def test_reader_names_the_record_with_a_bad_message(tmp_path):
    rec = make_info().to_json()
    good = {"agent": "alice", "index": 0, "step": 0, "plan": "p", "plan_type": "explore",
            "metadata": {"held": 0, "carrying": False}, "end_step": 1, "outcome": "completed", "subgoals_completed": 0}
    path = write_raw(tmp_path / "bad.mcap", rec, [("/decisions/alice", good), ("/decisions/alice", b"{not json")])
    with pytest.raises(TraceError, match=r"/decisions/alice #1: message is not valid JSON"):
        read_episode(path)
    missing = {k: v for k, v in good.items() if k != "plan_type"}
    path = write_raw(tmp_path / "bad2.mcap", rec, [("/decisions/alice", missing)])
    with pytest.raises(TraceError, match=r"/decisions/alice #0: required field 'plan_type'"):
        read_episode(path)


@pytest.mark.parametrize(("messages", "expected"), [
    ([("/decisions/alice", decision()), ("/decisions/alice", decision(index=1, step=10, plan_type="fly"))],
     r"/decisions/alice #1: plan type 'fly' is not in the episode's plan_types"),
    ([("/llm_calls/bob", llm_call(agent="bob", decision=None)), ("/llm_calls/bob", llm_call(agent="carol", decision=None))],
     r"/llm_calls/bob #1: agent 'carol' is not in the episode's agents"),
    ([("/decisions/bob", decision(agent="bob", outcome="done"))],
     r"/decisions/bob #0: outcome 'done' is not one of"),
    ([("/events", {"step": 3, "kind": "door", "agent": "zed", "plan_type": None, "detail": None})],
     r"/events #0: agent 'zed' is not in the episode's agents"),
])
def test_reader_names_a_message_outside_the_episode_vocabulary(tmp_path, messages, expected):
    path = write_raw(tmp_path / "bad.mcap", make_info().to_json(), messages)
    with pytest.raises(TraceError, match=expected):
        read_episode(path)


def test_reader_refuses_repeated_names_in_the_episode_record(tmp_path):
    rec = make_info().to_json() | {"plan_types": ["explore", "grasp", "explore"]}
    with pytest.raises(TraceError, match=r"plan_types: \['explore', 'grasp', 'explore'\] has non-unique elements"):
        read_episode(write_raw(tmp_path / "dup.mcap", rec, []))


def test_reader_sorts_messages_written_out_of_order(tmp_path):
    """Any order on the wire reads back as the documented order: by agent, then step."""
    msgs = [("/decisions/bob", decision(agent="bob", index=1, step=12, end_step=15)),
            ("/decisions/alice", decision(index=0, step=0, end_step=4)),
            ("/decisions/bob", decision(agent="bob", index=0, step=2, end_step=12)),
            ("/llm_calls/bob", llm_call(agent="bob", step=3)), ("/llm_calls/alice", llm_call(step=1)),
            ("/llm_calls/alice", llm_call(step=9)),
            ("/events", {"step": 7, "kind": "b", "agent": None, "plan_type": None, "detail": None}),
            ("/events", {"step": 5, "kind": "a", "agent": "bob", "plan_type": "grasp", "detail": None})]
    ep = read_episode(write_raw(tmp_path / "shuffled.mcap", make_info().to_json(), msgs))
    assert ep.decisions.select("agent", "index", "step").rows() == [("alice", 0, 0), ("bob", 0, 2), ("bob", 1, 12)]
    assert ep.decisions["agent_idx"].to_list() == [0, 1, 1]
    assert ep.llm_calls.select("agent", "step").rows() == [("alice", 1), ("alice", 9), ("bob", 3)]
    assert ep.events.select("kind", "agent_idx").rows() == [("a", 1), ("b", None)]


def test_reader_splits_a_batch_back_into_its_files(tmp_path):
    """Files decoded together come back one episode each, with their own rows only."""
    paths = []
    for k in range(3):
        msgs = [("/decisions/alice", decision(index=i, step=10 * i, end_step=10 * i + 5, plan=f"f{k}"))
                for i in range(k + 1)]
        paths.append(write_raw(tmp_path / f"e{k}.mcap", make_info(episode_id=f"e{k}").to_json(), msgs))
    eps = list(read_episodes(paths))
    assert [e.info.episode_id for e in eps] == ["e0", "e1", "e2"]
    assert [e.decisions["plan"].to_list() for e in eps] == [["f0"], ["f1"] * 2, ["f2"] * 3]
    assert [e.llm_calls.height for e in eps] == [0, 0, 0]


def test_streaming_yields_good_episodes_before_a_bad_file_and_can_stop_early(tmp_path):
    """Batches are decoded ahead on a thread; errors still surface in file order, and a
    consumer that stops early leaves nothing running."""
    a = write_small(tmp_path / "a.mcap")
    b = write_raw(tmp_path / "b.mcap", make_info(plan_types=("fly",)).to_json(), [("/decisions/alice", decision())])
    c = write_small(tmp_path / "c.mcap")
    it = read_episodes([a, b, c])
    assert next(it).path == str(a)
    with pytest.raises(TraceError, match=r"b.mcap: /decisions/alice #0: plan type 'explore'"):
        next(it)
    it = read_episodes([a, c, a], batch_messages=1)
    assert next(it).path == str(a)
    it.close()


# -- property test: any episode the writer accepts reads back unchanged ----------------------

_types = st.lists(st.text("abcdefgh ", min_size=1, max_size=8).map(str.strip).filter(bool),
                  min_size=1, max_size=5, unique=True)


@st.composite
def episodes(draw):
    plan_types = draw(_types)
    n_agents = draw(st.integers(1, 3))
    agents = tuple(Agent(f"a{k}", draw(st.sampled_from(["arm", "dog", "agent"]))) for k in range(n_agents))
    fields = (FieldSpec("n", "int", 2), FieldSpec("flag", "bool", 1))
    plans = {}
    for a in agents:
        step = 0
        seq = []
        for _ in range(draw(st.integers(0, 12))):
            dur = draw(st.integers(0, 20))
            seq.append(dict(step=step, end_step=step + dur, plan_type=draw(st.sampled_from(plan_types)),
                            plan=draw(st.text(max_size=12)), n=draw(st.integers(-1000, 10**6)),
                            flag=draw(st.booleans()), outcome=draw(st.sampled_from(["completed", "canceled", "failed"])),
                            latency=draw(st.floats(0, 100, allow_nan=False)), tin=draw(st.integers(0, 10**6))))
            step += dur + draw(st.integers(0, 3))
        plans[a.id] = seq
    budget = max([p["end_step"] for s in plans.values() for p in s] + [1])
    info = make_info(agents=agents, plan_types=tuple(plan_types), metadata_fields=fields, step_budget=budget)
    return info, plans


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(episodes())
def test_property_round_trip(tmp_path, ep):
    info, plans = ep
    path = tmp_path / "p.mcap"
    with TraceWriter(path, info) as w:
        for agent, seq in plans.items():
            for p in seq:
                w.begin_plan(agent, step=p["step"], plan=p["plan"], plan_type=p["plan_type"],
                             metadata={"n": p["n"], "flag": p["flag"]})
                w.llm_call(agent, step=p["step"], latency_s=p["latency"], input_tokens=p["tin"], output_tokens=1,
                           model="m", plan=p["plan"])
                w.end_plan(agent, end_step=p["end_step"], outcome=p["outcome"])
    got = read_episode(path)
    want = [(a, k, p["step"], p["end_step"], p["plan"], p["plan_type"], p["outcome"], p["n"], p["flag"])
            for a, seq in plans.items() for k, p in enumerate(seq)]
    cols = ["agent", "index", "step", "end_step", "plan", "plan_type", "outcome", "meta.n", "meta.flag"]
    assert got.decisions.select(cols).rows() == want
    types = list(info.plan_types)
    assert got.decisions["plan_type_id"].to_list() == [types.index(w[5]) for w in want]
    assert got.llm_calls["latency_s"].to_list() == [p["latency"] for s in plans.values() for p in s]
    assert got.llm_calls["input_tokens"].sum() == sum(p["tin"] for s in plans.values() for p in s)
    assert got.metadata_array().dtype == np.int64
    assert isinstance(got.decisions, pl.DataFrame)


def test_a_directory_leaves_out_its_train_folder_unless_asked(tmp_path):
    write_small(tmp_path / "e0.mcap", episode_id="eval0")
    write_small(tmp_path / "train" / "t0.mcap", episode_id="train0")
    write_small(tmp_path / "b" / "train" / "t1.mcap", episode_id="train1")
    assert [e.info.episode_id for e in read_episodes(tmp_path)] == ["eval0"]
    assert [e.info.episode_id for e in read_episodes(tmp_path / "train")] == ["train0"]
    got = [e.info.episode_id for e in read_episodes(tmp_path, include_train=True)]
    assert sorted(got) == ["eval0", "train0", "train1"]


# -- format 1.1 -----------------------------------------------------------------------------------


def test_the_writer_records_progress_purposes_end_step_and_the_sync_wall_clock(tmp_path):
    with TraceWriter(tmp_path / "e.mcap", make_info()) as w:
        meta = {"held": 0, "carrying": False}
        w.decision("alice", step=0, end_step=4, plan="explore <a>", plan_type="explore", metadata=meta,
                   outcome="failed", productive=False)
        w.llm_call("alice", step=0, latency_s=1.5, input_tokens=1, output_tokens=1, model="m", plan="explore <a>",
                   decision=0, purpose="oracle")
        w.llm_call("alice", step=0, latency_s=0.25, input_tokens=1, output_tokens=1, model="m", plan="explore <a>",
                   decision=0)
        w.decision("alice", step=4, end_step=9, plan="grasp <b>", plan_type="grasp", metadata=meta,
                   subgoals_completed=1, productive=True)
        w.decision("bob", step=0, end_step=7, plan="go to <c>", plan_type="go to", metadata=meta, outcome="canceled")
        with pytest.raises(TraceError, match="cannot be productive"):
            w.decision("bob", step=7, end_step=8, plan="x", plan_type="go to", metadata=meta, outcome="failed",
                       productive=True)
        with pytest.raises(TraceError, match="purpose must be one of"):
            w.llm_call("bob", step=0, latency_s=1, input_tokens=1, output_tokens=1, model="m", plan="x", purpose="chat")
        w.finish(success=False, subgoals_done=1, end_step=12)
    ep = read_episode(tmp_path / "e.mcap")
    assert ep.info.format_version == S.FORMAT_VERSION == "1.3"
    assert ep.decisions["productive"].to_list() == [False, True, False]  # bob's canceled plan: the default
    assert ep.llm_calls["purpose"].to_list() == ["oracle", "plan"]
    assert (ep.info.end_step, ep.info.wall_clock_us) == (12, 12 * 500_000 + 1_500_000 + 250_000)


def test_a_1_0_trace_reads_with_derived_progress_flags(tmp_path):
    rec = make_info(format_version="1.0").to_json()
    msgs = [("/decisions/alice", decision(outcome="completed")),
            ("/decisions/alice", decision(index=1, step=10, end_step=12, outcome="failed")),
            ("/decisions/alice", decision(index=2, step=12, end_step=14, outcome="canceled", subgoals_completed=1)),
            ("/llm_calls/alice", llm_call())]
    ep = read_episode(write_raw(tmp_path / "old.mcap", rec, msgs))
    assert ep.info.format_version == "1.0" and ep.info.end_step is None and ep.info.wall_clock_us is None
    assert ep.decisions["productive"].to_list() == [True, False, True]
    assert ep.llm_calls["purpose"].to_list() == ["plan"]


def test_an_unknown_call_purpose_is_refused_by_the_reader(tmp_path):
    msgs = [("/decisions/alice", decision()), ("/llm_calls/alice", llm_call(purpose="chat"))]
    with pytest.raises(TraceError, match=r"/llm_calls/alice #0: purpose 'chat' is not one of"):
        read_episode(write_raw(tmp_path / "bad.mcap", make_info().to_json(), msgs))
