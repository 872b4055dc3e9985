"""Issue #13, "Reliability": every defect it lists, pinned by a test that fails without its fix.

Each test names the item it pins. The crafted files are small and built here (or by
:mod:`tracefactory`), so the whole module runs in seconds.
"""

from __future__ import annotations

import io
import json
import re
import struct
import warnings
from pathlib import Path

import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tracefactory import write_small

from cachesim.cli import EXIT_BROKEN_PIPE, main
from cachesim.errors import REQUIRE_CRC_ENV, ConfigError, TraceError, UncheckedTraceWarning
from cachesim.trace.records import MAGIC, read_contents
from cachesim.trace.summary import summarize

BUNDLED_MAT = Path(__file__).resolve().parents[1] / "traces" / "tdw-mat" / "gpt-5"

_FOOTER = 1 + 8 + 8 + 8 + 4


def _without_crcs(data: bytes) -> bytes:
    """The same file with its data-section and summary CRCs set to 0 (legal MCAP: "not
    computed"); the chunks keep theirs."""
    out = bytearray(data)
    footer_at = len(out) - 8 - _FOOTER
    summary_start = struct.unpack_from("<Q", out, footer_at + 9)[0]
    struct.pack_into("<I", out, footer_at + 25, 0)
    struct.pack_into("<I", out, summary_start - 4, 0)
    return bytes(out)


@pytest.fixture
def small(tmp_path: Path) -> Path:
    return write_small(tmp_path / "ev" / "e0.mcap")


# -- 1. never write over an input ------------------------------------------------------------

def test_1_events_naming_an_input_trace_is_refused(small: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = small.read_bytes()
    assert main(["replay", str(small), "--strategy", "sync", "--json", "--events", str(small)]) == 2
    assert "--events" in capsys.readouterr().err
    assert small.read_bytes() == before


def test_1_events_never_replaces_a_file_that_is_not_parquet(small: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    notes = tmp_path / "notes.txt"
    notes.write_text("mine")
    assert main(["replay", str(small), "--strategy", "sync", "--events", str(notes)]) == 2
    assert notes.read_text() == "mine"
    assert "not a Parquet file" in capsys.readouterr().err
    # A Parquet file (an earlier event log) is replaced, whole, and nothing is left beside it.
    out = tmp_path / "events.parquet"
    pl.DataFrame({"x": [1]}).write_parquet(out)
    assert main(["replay", str(small), "--strategy", "sync", "--events", str(out)]) == 0
    assert "strategy" in pl.read_parquet(out).columns
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ev", "events.parquet", "notes.txt"]


# -- 6. info verifies checksums --------------------------------------------------------------

def test_6_info_detects_every_flipped_bit_or_reports_the_same(small: Path, tmp_path: Path) -> None:
    """Flip one bit in every 5th byte: the summary is either refused or unchanged."""
    good = small.read_bytes()
    want = summarize(str(small)).to_json()
    bad = tmp_path / "bad.mcap"
    for at in range(len(MAGIC), len(good), 5):
        flipped = bytearray(good)
        flipped[at] ^= 0x10
        bad.write_bytes(flipped)
        try:
            got = summarize(str(bad)).to_json()
        except TraceError:
            continue
        got["file"] = want["file"]
        assert got == want, f"a flip at byte {at} changed the summary"


# -- 8. a closed pipe is not success ---------------------------------------------------------

class _ClosedPipe(io.StringIO):
    def write(self, s: str) -> int:
        raise BrokenPipeError

    def fileno(self) -> int:
        raise io.UnsupportedOperation


@pytest.mark.parametrize("command", ["validate", "info"])
def test_8_closed_pipe_is_never_success(command: str, small: Path, tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    broken = tmp_path / "ev" / "broken.mcap"
    broken.write_bytes(small.read_bytes()[:100])
    monkeypatch.setattr("sys.stdout", _ClosedPipe())
    assert main([command, str(tmp_path / "ev")]) == EXIT_BROKEN_PIPE


# -- 9. files without checksums --------------------------------------------------------------

def test_9_a_file_without_crcs_warns_and_strict_refuses(small: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    bare = tmp_path / "bare.mcap"
    bare.write_bytes(_without_crcs(small.read_bytes()))
    with pytest.warns(UncheckedTraceWarning, match="no checksum"):
        read_contents(str(bare))
    with pytest.warns(UncheckedTraceWarning, match="no checksum"):
        summarize(str(bare))
    monkeypatch.setenv(REQUIRE_CRC_ENV, "1")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(TraceError, match="no checksum"):
            read_contents(str(bare))
        read_contents(str(small))   # a file with CRCs reads without a word
    monkeypatch.delenv(REQUIRE_CRC_ENV)
    assert main(["--require-crc", "replay", str(bare), "--strategy", "sync"]) == 2
    assert "no checksum" in capsys.readouterr().err
    assert REQUIRE_CRC_ENV not in __import__("os").environ
    with warnings.catch_warnings():
        warnings.simplefilter("default", UncheckedTraceWarning)
        assert main(["replay", str(bare), "--strategy", "sync", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["episodes"] == 1
    assert err.startswith(f"cachesim: warning: {bare}: the data section and the summary section have no checksum")


# -- 2. a sweep decodes the bytes it planned with --------------------------------------------

def _sweep_doc(folder: Path) -> dict:
    return {"sweep": {"name": "r"}, "corpus": [{"name": "c", "traces": [str(folder / "*.mcap")]}],
            "strategy": [{"name": "sync"}]}


@pytest.mark.parametrize("workers", [1, 2])
def test_2_a_trace_replaced_after_planning_gives_no_rows(tmp_path: Path, workers: int) -> None:
    from cachesim.sweep import ResultStore, plan_from_dict, run_sweep
    from cachesim.synth.generator import generate

    folder = tmp_path / "c"
    generate("tdw-mat", "gpt-5", 2, 0, folder)
    plan = plan_from_dict(_sweep_doc(folder))
    first, second = sorted(folder.glob("*.mcap"))
    first.write_bytes(second.read_bytes())          # `synth --out` or `make traces` during the sweep
    with pytest.raises(TraceError, match=rf"{first.name}.*changed since the sweep was planned"):
        run_sweep(plan, tmp_path / "out", workers=workers)
    assert ResultStore(tmp_path / "out").done() == set()


# -- 3. one sweep per folder, by an OS lock; rows counted once --------------------------------

_HOLD = """
import sys, time
from cachesim.sweep.store import ResultStore
s = ResultStore(sys.argv[1]); s.lock()
open(sys.argv[1] + "/.lock", "w").close()   # the pid not yet written: the racy window of #13
print("locked", flush=True)
time.sleep(60)
"""


def test_3_a_held_lock_with_an_empty_file_is_not_taken_as_stale(tmp_path: Path) -> None:
    import subprocess
    import sys

    from cachesim.errors import ConfigError
    from cachesim.sweep import ResultStore

    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(ConfigError, match="in use by another sweep"):
            ResultStore(tmp_path).lock()
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
    s = ResultStore(tmp_path)       # the kernel dropped the dead holder's lock
    s.lock()
    s.unlock()


def test_3_reading_counts_a_trial_episode_once(tmp_path: Path) -> None:
    from cachesim.sweep import ResultStore, read_results

    rows = pl.DataFrame({"trial_id": ["a", "a", "b"], "episode": [0, 1, 0], "x": [1.0, 2.0, 3.0]})
    for _ in range(2):                  # two runs that both wrote the same trials
        ResultStore(tmp_path).write(rows)
    assert len(ResultStore(tmp_path).parts()) == 2
    assert read_results(tmp_path).equals(rows)


# -- 11. a sweep removes only its own temporary files -----------------------------------------

def test_11_sweep_lock_keeps_a_users_tmp_files(tmp_path: Path) -> None:
    from cachesim.sweep import ResultStore
    from cachesim.sweep.store import TMP_PREFIX

    mine = tmp_path / f"{TMP_PREFIX}notes.txt"
    mine.write_text("mine")
    torn = tmp_path / f"{TMP_PREFIX}part-00000001-abc.parquet"
    torn.write_bytes(b"PAR1 torn")
    s = ResultStore(tmp_path)
    s.lock()
    s.unlock()
    assert mine.read_text() == "mine" and not torn.exists()


# -- 7. one seed rule everywhere -------------------------------------------------------------

@pytest.mark.parametrize("seed", [-1, 2 ** 32, "0", 1.7, True, None])
def test_7_the_api_refuses_seeds_outside_the_rule(small: Path, seed: object) -> None:
    from cachesim.errors import ConfigError
    from cachesim.replay import replay
    from cachesim.synth.generator import episode_seed

    with pytest.raises(ConfigError, match=r"seed: expected an integer in \[0, 2\*\*32\)"):
        replay(str(small), strategy="sync", seed=seed)
    with pytest.raises(ConfigError, match=r"seed: expected an integer"):
        episode_seed("tdw-mat", seed, 0)


@pytest.mark.parametrize("command", [["replay", "X"], ["synth", "--benchmark", "tdw-mat", "--out", "O"],
                                     ["record", "babyai", "--out", "O"]])
@pytest.mark.parametrize("seed", ["-1", "4294967296", "1.5"])
def test_7_every_command_refuses_seeds_outside_the_rule(command: list[str], seed: str,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([*command, "--seed", seed])
    assert exc.value.code == 2
    assert f"--seed: expected an integer in [0, 2**32); got {seed}" in capsys.readouterr().err.replace("'", "")


def test_7_the_largest_seed_is_accepted_and_reported(small: Path) -> None:
    from cachesim.replay import replay

    r = replay(str(small), strategy="speculative", seed=2 ** 32 - 1, record_events=False)
    assert r.config["seed"] == 2 ** 32 - 1


# -- 4 and 5. one rule set: what validate rejects, no read accepts ----------------------------

def _rec(**over: object) -> dict:
    from tracefactory import make_info

    return make_info().to_json() | over


def _agents(*ids: str) -> list[dict]:
    return [{"id": a, "role": "agent"} for a in ids]


_D = ("/decisions/alice",)
BAD_FILES = {
    # 4: duplicated or dropped messages (as chunk surgery with valid CRCs gives), against the totals
    "duplicated": (None, [("/decisions/alice", "d0"), ("/decisions/alice", "d0")], "indices must run"),
    "dropped": (_rec(totals={"decisions": 2, "llm_calls": 0, "events": 0}), [("/decisions/alice", "d0")],
                "totals.decisions is 2 but the file holds 1"),
    "negative tokens": (None, [("/decisions/alice", "d0"), ("/llm_calls/alice", {"input_tokens": -5})],
                        "input_tokens: -5 is less than the minimum of 0"),
    "negative budget": (_rec(step_budget=-100), [], "step_budget: -100 is less than the minimum of 1"),
    "agent differs from channel": (None, [("/decisions/alice", {"agent": "bob"})], "does not match the channel's agent"),
    "agent id with a slash": (_rec(agents=_agents("a/b")), [("/decisions/a/b", {"agent": "a/b"})], "does not match"),
    "channel of an unknown agent": (None, [("/decisions/carol", {"agent": "carol"})], "not in the episode's agents"),
    "missing metadata field": (None, [("/decisions/alice", {"metadata": {"held": 1}})], "lacks declared fields"),
    "null metadata": (None, [("/decisions/alice", {"metadata": None})], "metadata"),
    "missing record": ("none", [], "not a cachesim episode trace"),
    "calls going back": (None, [("/decisions/alice", "d0"), ("/llm_calls/alice", {"step": 5}),
                                ("/llm_calls/alice", {"step": 2})], "steps must not decrease"),
    "duplicate metadata fields": (_rec(metadata_fields=[{"name": "held", "type": "int"}, {"name": "held", "type": "int"}]),
                                  [], "metadata field names are not unique"),
    # 5: bounds, so that no arithmetic wraps and no rate exceeds 1
    "sub-goals past the total": (None, [("/decisions/alice", {"subgoals_completed": 1000})],
                                 "subgoals_completed 1000 > the episode's subgoals_total 4"),
    "tokens past int64 sums": (None, [("/decisions/alice", "d0"), ("/llm_calls/alice", {"input_tokens": 2 ** 62})],
                               "input_tokens: 4611686018427387904 is greater than the maximum of 1e+09"),
    "latency of 1e12 s": (None, [("/decisions/alice", "d0"), ("/llm_calls/alice", {"latency_s": 1e12})],
                          "latency_s: 1000000000000.0 is greater than the maximum of 86400"),
    "seconds per step": (_rec(seconds_per_step=1e9), [], "seconds_per_step: 1000000000.0 is greater than the maximum"),
    # 13: validate accepted these and replay crashed
    "seconds per step NaN": (_rec(seconds_per_step=float("nan")), [], "seconds_per_step: must be a finite number"),
    "seconds per step infinite": (_rec(seconds_per_step=float("inf")), [], "seconds_per_step: must be a finite number"),
}


def _crafted(tmp_path: Path, name: str) -> Path:
    from tracefactory import decision, llm_call, make_info, write_raw

    record, messages, _ = BAD_FILES[name]
    msgs = []
    for topic, over in messages:
        base = decision if topic.startswith("/decisions/") else llm_call
        msgs.append((topic, base(**({} if over == "d0" else over))))
    rec = None if record == "none" else (record or make_info().to_json())
    return write_raw(tmp_path / "bad.mcap", rec, msgs)


@pytest.mark.parametrize("name", list(BAD_FILES))
def test_4_5_every_read_refuses_what_validate_rejects(name: str, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    from cachesim.trace import read_episode
    from cachesim.trace.validate import validate_file

    path = _crafted(tmp_path, name)
    expected = BAD_FILES[name][2]
    problems = validate_file(str(path))
    assert any(expected in p.message for p in problems), problems
    with pytest.raises(TraceError, match=re.escape(expected)) as exc:
        read_episode(path)
    assert exc.value.path == str(path)
    for command in (["replay", str(path), "--strategy", "sync"], ["locality", str(path)]):
        assert main(command) == 2
        assert expected in capsys.readouterr().err


def test_4_validate_and_the_reader_agree_on_a_good_file(small: Path) -> None:
    from cachesim.trace import read_episode
    from cachesim.trace.validate import validate_file

    assert validate_file(str(small)) == []
    assert read_episode(small).decisions.height == 5


@pytest.mark.parametrize(("delay", "message"), [
    ("constant:seconds=1e12", "constant delay: seconds must be finite, >= 0 and at most 86400"),
    ("recorded:scale=1e300", "recorded delay: scale must be finite, >= 0 and at most 1000"),
    ("lognormal:sigma=50", "lognormal delay: sigma must be finite, >= 0 and at most 4"),
    ("ttft+tpot:tpot_s=1e9", "ttft+tpot delay: tpot_s must be finite, >= 0 and at most 60"),
])
def test_5_delay_parameters_are_bounded(small: Path, delay: str, message: str,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(small), "--strategy", "sync", "--delay", delay]) == 2
    assert message in capsys.readouterr().err


def test_5_a_wrapped_counter_is_refused_not_reported() -> None:
    import numpy as np

    from cachesim.engine.layout import C, S
    from cachesim.errors import ConfigError
    from cachesim.metrics import _check_counters
    from cachesim.replay_sums import replay_sums

    c = np.zeros((2, len(C)), dtype=np.int64)
    ids = ["e6", "e7"]
    one = np.ones(2, dtype=np.int64)

    def check() -> None:
        negative = replay_sums(c, np.zeros((2, len(S)), dtype=np.int64), one, np.arange(2), one, np.zeros((1, 4)),
                               np.zeros(2, dtype=np.int64), np.zeros((2, 5), dtype=np.int64))[-1]
        _check_counters(c, negative, np.array([0, 1]), ids.__getitem__)

    check()
    c[1, C.WAIT_US] = -(2 ** 63)
    with pytest.raises(ConfigError, match="episode 'e7': the replay's wait_us counter overflowed"):
        check()


# -- 10. a killed synth leaves no corpus that looks complete ---------------------------------

def test_10_synth_writes_a_manifest_last_and_reads_check_it(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    from cachesim.trace import trace_paths
    from cachesim.trace.manifest import MANIFEST_NAME

    out = tmp_path / "corpus"
    assert main(["synth", "--benchmark", "tdw-mat", "--episodes", "3", "--train-episodes", "1",
                 "--out", str(out)]) == 0
    doc = json.loads((out / MANIFEST_NAME).read_text())
    assert doc["complete"] is True and len(doc["files"]) == 4
    assert len(trace_paths(out)) == 3
    capsys.readouterr()
    # A run killed after some files: the manifest it wrote first says unfinished.
    first = sorted(out.glob("*.mcap"))[0]
    (out / MANIFEST_NAME).write_text(json.dumps({"manifest_version": 1, "complete": False}))
    for command in (["validate", str(out)], ["replay", str(out), "--strategy", "sync"]):
        assert main(command) != 0
        assert "never finished" in capsys.readouterr().err
    # A finished corpus that lost a file, or gained one.
    assert main(["synth", "--benchmark", "tdw-mat", "--episodes", "3", "--train-episodes", "1",
                 "--out", str(out)]) == 0
    first.unlink()
    with pytest.raises(TraceError, match="listed in the manifest but missing"):
        trace_paths(out)
    (out / "train").rename(tmp_path / "elsewhere")
    with pytest.raises(TraceError, match="listed in the manifest but missing"):
        trace_paths(out)


# -- 11. smaller ones ------------------------------------------------------------------------

def test_11_locality_on_an_empty_folder_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["locality", str(tmp_path)]) == 2
    assert "no trace (*.mcap) found" in capsys.readouterr().err


def _writer(path: Path):
    from tracefactory import make_info

    from cachesim.trace.writer import TraceWriter

    return TraceWriter(path, make_info())


@pytest.mark.parametrize(("record", "message"), [
    (lambda w: (w.decision("alice", step=5, end_step=8, plan="p", plan_type="explore", metadata={"held": 0, "carrying": False}),
                w.decision("alice", step=2, end_step=3, plan="p", plan_type="explore", metadata={"held": 0, "carrying": False})),
     "steps must not decrease"),
    (lambda w: w.decision("alice", step=5, end_step=500, plan="p", plan_type="explore",
                          metadata={"held": 0, "carrying": False}), "exceeds the step budget"),
    (lambda w: w.decision("alice", step=0, end_step=3, plan="p", plan_type="explore", available=["fly"],
                          metadata={"held": 0, "carrying": False}), "available plan type 'fly'"),
    (lambda w: w.llm_call("alice", step=2.7, latency_s=1.0, input_tokens=1, output_tokens=1, model="m", plan="p"),
     "step must be an integer; got 2.7"),
    (lambda w: w.decision("alice", step=0, end_step=3, plan="p", plan_type="explore",
                          metadata={"held": 1.5, "carrying": False}), "metadata 'held' must be an integer"),
])
def test_11_trace_writer_writes_nothing_validate_rejects(tmp_path: Path, record, message: str) -> None:
    path = tmp_path / "w.mcap"
    with pytest.raises(TraceError, match=re.escape(message)):
        with _writer(path) as w:
            record(w)
    assert list(tmp_path.iterdir()) == []


def test_11_trace_writer_refuses_data_after_close(tmp_path: Path) -> None:
    w = _writer(tmp_path / "w.mcap")
    w.close()
    with pytest.raises(TraceError, match="the writer is closed"):
        w.event(step=1, kind="late")


def test_11_duplicate_json_keys_are_refused(tmp_path: Path) -> None:
    from tracefactory import decision, make_info, write_raw

    from cachesim.trace import read_episode
    from cachesim.trace.reader import decode_episode_record
    from cachesim.trace.validate import validate_file

    twice = (b'{"agent":"alice","index":0,"step":0,"plan":"p","plan_type":"explore","plan_type":"grasp",'
             b'"metadata":{"held":0,"carrying":false},"end_step":1,"outcome":"completed","subgoals_completed":0}')
    path = write_raw(tmp_path / "dup.mcap", make_info().to_json(), [("/decisions/alice", decision()),
                                                                     ("/decisions/alice", twice)])
    assert any("key 'plan_type' appears twice" in p.message for p in validate_file(str(path)))
    with pytest.raises(TraceError, match=r"/decisions/alice #1: .*key 'plan_type' appears twice in one object"):
        read_episode(path)
    record = make_info().to_json()
    text = json.dumps(record)[:-1] + ', "success": true}'
    with pytest.raises(TraceError, match="key 'success' appears twice"):
        decode_episode_record("x.mcap", {"cachesim.episode": {"format_version": "1.2", "episode": text}})


# -- fuzz: validate and the reader agree on every crafted file --------------------------------

_FUZZ_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-3, 3), st.integers(-(2 ** 63), 2 ** 63 - 1),
    st.sampled_from([0, 1, 4, 99, 100, 101, 2 ** 31, 10 ** 9 + 1, 2 ** 62, 2 ** 64]),
    st.floats(allow_nan=False, allow_infinity=False, width=64), st.sampled_from([0.5, 1e12, -0.0]),
    st.sampled_from(["", "alice", "bob", "carol", "explore", "grasp", "fly", "completed", "failed", "oracle"]),
    st.lists(st.sampled_from(["explore", "grasp", "fly"]), max_size=2),
)


def _base_messages() -> list[tuple[str, dict]]:
    from tracefactory import decision, llm_call

    return [("/decisions/alice", decision()), ("/decisions/alice", decision(index=1, step=10, end_step=20)),
            ("/decisions/bob", decision(agent="bob")), ("/llm_calls/alice", llm_call()),
            ("/llm_calls/alice", llm_call(step=10, decision=1)), ("/llm_calls/bob", llm_call(agent="bob")),
            ("/events", {"step": 3, "kind": "door", "agent": "bob", "plan_type": None, "detail": None})]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(st.tuples(st.integers(0, 7), st.sampled_from(
    ["agent", "index", "step", "end_step", "plan_type", "available", "outcome", "subgoals_completed", "productive",
     "latency_s", "input_tokens", "output_tokens", "decision", "purpose", "kind", "metadata", "held",
     "step_budget", "subgoals_total", "seconds_per_step", "totals"]), _FUZZ_VALUES), min_size=1, max_size=3))
def test_fuzz_validate_and_the_reader_agree(tmp_path: Path, edits) -> None:
    """Any edit of fields (the crafted classes above are some of them): the file validates
    exactly when it reads, a read fails only with a TraceError, and a file both accept reads
    to episodes the rules hold for (no negative tokens, nothing past the budget)."""
    from tracefactory import make_info, write_raw

    from cachesim.trace import read_episode
    from cachesim.trace.validate import validate_file

    record = make_info().to_json()
    messages = _base_messages()
    for at, name, value in edits:
        if at == 7:
            record[name if name in record else "step_budget"] = value
        elif name == "held":
            meta = messages[at][1].get("metadata")
            messages[at][1]["metadata"] = {**(meta if isinstance(meta, dict) else {}), "held": value}
        else:
            messages[at][1][name] = value
    path = write_raw(tmp_path / "fuzz.mcap", record, messages)
    problems = validate_file(str(path))
    try:
        ep = read_episode(path)
    except TraceError as exc:
        assert problems, f"the reader refuses a file validate accepts: {exc}"
        return
    assert not problems, f"the reader accepts a file validate rejects: {problems}"
    assert (ep.llm_calls["input_tokens"] >= 0).all() and (ep.decisions["end_step"] <= ep.info.step_budget).all()


_LEAVES = st.one_of(st.none(), st.booleans(), st.integers(-3, 2 ** 70), st.floats(), st.text(max_size=5),
                    st.sampled_from(["sync", "agenticcache", "recorded", "lognormal", "queue", "auto", "gpt-5",
                                     "trace", "explore", "go to", "<s>", "success", "wait"]))


def _tree(keys: list[str]):
    return st.recursive(_LEAVES, lambda c: st.one_of(st.lists(c, max_size=3), st.dictionaries(st.sampled_from(keys), c,
                                                                                              max_size=3)),
                        max_leaves=8)


@pytest.fixture(scope="module")
def fuzz_corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from cachesim.synth.generator import generate

    root = tmp_path_factory.mktemp("fuzz") / "c"
    generate("tdw-mat", "gpt-5", 2, 0, root, train_episodes=1)
    return root


_KNOBS = ["name", "start", "stop", "step", "num", "log", "order", "capacity", "scale", "slots", "base", "warm",
          "updates", "seconds", "sigma", "undo_steps", "blocking", "seeds", "target_model", "stream", "rpm"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sweep=st.dictionaries(st.sampled_from(["name", "seeds", "target_model", "stream"]), _tree(_KNOBS), max_size=2),
       strategy=st.lists(st.dictionaries(st.sampled_from(_KNOBS + ["policy"]), _tree(_KNOBS), max_size=3),
                         min_size=1, max_size=2),
       delay=st.lists(st.dictionaries(st.sampled_from(_KNOBS), _tree(_KNOBS), max_size=3), max_size=2),
       engine=st.dictionaries(st.sampled_from(["undo_steps", "blocking", "skip_unproductive"]), _tree(_KNOBS), max_size=2))
def test_fuzz_a_sweep_file_is_planned_or_refused_with_a_cachesim_error(fuzz_corpus: Path, sweep, strategy, delay,
                                                                      engine) -> None:
    from cachesim.errors import CachesimError
    from cachesim.sweep import plan_from_dict

    doc = {"sweep": sweep, "corpus": [{"name": "c", "traces": [str(fuzz_corpus / "*.mcap")],
                                       "prefill": str(fuzz_corpus / "train")}],
           "strategy": strategy, "delay": delay, "engine": engine}
    try:
        plan_from_dict(doc)
    except CachesimError:
        pass


_CACHE_KEYS = ["bigrams", "success", "failure", "unigrams", "agent", "cache", "format", "entries", "context", "next",
               "count", "benchmark", "version", "cachesim_prefill", "sources", "transitions", "field_map", ""]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=_tree(_CACHE_KEYS), strict=st.booleans())
def test_fuzz_importers_refuse_any_json_with_a_cachesim_error(tmp_path: Path, doc, strict: bool) -> None:
    from cachesim.cachefiles import parse_cache_bytes
    from cachesim.errors import CachesimError
    from cachesim.prefill import Prefill

    data = json.dumps(doc).encode()
    path = tmp_path / "x.json"
    path.write_bytes(data)
    for read in (lambda: parse_cache_bytes(data, "x.json", strict=strict), lambda: Prefill.load(path)):
        try:
            read()
        except CachesimError:
            pass


def test_1_import_cache_never_writes_over_an_input_or_a_foreign_file(artifact: Path, tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    src = tmp_path / "cache.txt"
    shutil.copy(artifact / "tdw-mat/action_2gram_grouped_by_start_v2.txt", src)
    before = src.read_bytes()
    assert main(["import-cache", str(src), "--out", str(src)]) == 2
    assert "is also an input" in capsys.readouterr().err and src.read_bytes() == before
    notes = tmp_path / "notes.json"
    notes.write_text('{"mine": 1}')
    assert main(["import-cache", str(src), "--out", str(notes)]) == 2
    assert "is not a prefill file" in capsys.readouterr().err and notes.read_text() == '{"mine": 1}'
    prefill = tmp_path / "p.json"
    assert main(["import-cache", str(src), "--out", str(prefill)]) == 0
    assert main(["import-cache", str(src), "--out", str(prefill)]) == 0   # an earlier prefill is replaced


def test_11_trace_writer_refuses_repeated_metadata_fields_and_unknown_call_plan_types(tmp_path: Path) -> None:
    from tracefactory import make_info

    from cachesim.trace.episode import FieldSpec
    from cachesim.trace.writer import TraceWriter

    info = make_info(metadata_fields=(FieldSpec("held", "int", 1), FieldSpec("held", "int", 1)))
    with pytest.raises(TraceError, match=r"metadata field names are not unique: .*\['held', 'held'\]"):
        with TraceWriter(tmp_path / "a.mcap", info) as w:
            w.decision("alice", step=0, end_step=3, plan="p", plan_type="explore", metadata={"held": 0})
    with pytest.raises(TraceError, match="plan type 'fly' is not in the episode's plan_types"):
        with _writer(tmp_path / "b.mcap") as w:
            w.llm_call("alice", step=0, latency_s=1.0, input_tokens=1, output_tokens=1, model="m", plan="p",
                       plan_type="fly")
    assert list(tmp_path.iterdir()) == []


# -- 12 (part). A FIFO named *.mcap is refused, not waited on ---------------------------------

def test_12_a_fifo_named_mcap_is_refused_without_blocking(small: Path) -> None:
    import os
    import subprocess
    import sys

    fifo = small.parent / "pipe.mcap"
    os.mkfifo(fifo)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    for command in (["validate", str(small.parent)], ["info", str(fifo)], ["replay", str(fifo), "--strategy", "sync"]):
        done = subprocess.run([sys.executable, "-m", "cachesim.cli", *command], capture_output=True, text=True,
                              timeout=120, env=env)
        assert done.returncode != 0 and "not a regular file" in done.stdout + done.stderr, command


# -- 13 (part). A damaged or foreign part in a results folder is named, not a traceback --------

@pytest.mark.parametrize("content", [b"PAR1 torn", "foreign"])
def test_13_a_damaged_or_foreign_part_is_named(tmp_path: Path, content: bytes | str) -> None:
    from cachesim.errors import ConfigError
    from cachesim.sweep import ResultStore

    store = ResultStore(tmp_path)
    store.write(pl.DataFrame({"trial_id": ["a"], "episode": [0], "x": [1.0]}))
    bad = tmp_path / "part-00000009-bad.parquet"
    if content == "foreign":
        pl.DataFrame({"y": [1]}).write_parquet(bad)
    else:
        bad.write_bytes(content)
    for read in (ResultStore(tmp_path).done, ResultStore(tmp_path).read, ResultStore(tmp_path).schema):
        with pytest.raises(ConfigError, match=rf"{bad.name}: not a (readable )?results part"):
            read()


def test_13_os_errors_and_ctrl_c_exit_with_a_message_not_a_traceback(tmp_path: Path, capsys) -> None:
    import argparse

    from cachesim import cli

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder\n")
    code = cli.main(["synth", "--benchmark", "tdw-mat", "--episodes", "1", "--out", str(blocker / "out")])
    err = capsys.readouterr().err
    assert code == 2 and f"cachesim synth: error: {blocker}" in err and "Traceback" not in err

    def interrupted(args: argparse.Namespace) -> int:
        raise KeyboardInterrupt

    assert cli._run(argparse.Namespace(command="sweep", func=interrupted)) == cli.EXIT_INTERRUPTED == 130
    assert capsys.readouterr().err == "cachesim sweep: interrupted\n"


def test_13_sweep_workers_leave_ctrl_c_to_the_main_process() -> None:
    import subprocess
    import sys

    code = ("import os, signal\nfrom cachesim.sweep.executors import _ignore_sigint\n_ignore_sigint()\n"
            "os.kill(os.getpid(), signal.SIGINT)\nprint('still running')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "still running"


@pytest.mark.parametrize("delay, message", [
    ("queue:base=recorded,slots=1000000000000000000000", "slots must be between 1 and 100000"),
    ("queue:base=recorded,rpm=1e12", "rpm must be > 0 and at most 100000"),
])
def test_13_queue_sizes_are_bounded(delay: str, message: str, capsys) -> None:
    assert main(["replay", str(BUNDLED_MAT), "--strategy", "sync", "--delay", delay]) == 2
    assert message in capsys.readouterr().err


def test_13_a_nan_price_is_refused(tmp_path: Path, capsys) -> None:
    prices = tmp_path / "p.json"
    prices.write_text('{"gpt-5": [NaN, 1]}')
    assert main(["replay", str(BUNDLED_MAT), "--strategy", "sync", "--prices", str(prices)]) == 2
    assert "price of 'gpt-5' must be finite" in capsys.readouterr().err


def test_12_a_sweep_counts_its_trials_before_building_them(tmp_path: Path) -> None:
    from cachesim.sweep import plan_from_dict
    from cachesim.sweep.config import MAX_TRIALS

    corpus = {"name": "mat", "traces": str(BUNDLED_MAT / "*.mcap")}
    grid = {"name": "agenticcache", "period_factor": {"start": 0.5, "stop": 5.0, "num": 1000},
            "chain_max": {"start": 1, "stop": 1000, "step": 1}}
    with pytest.raises(ConfigError, match=r"strategy\[\d\]: 1,000,000 combinations .* more than sweep.max_trials"):
        plan_from_dict({"corpus": [corpus], "strategy": [grid], "sweep": {"max_trials": 999_999}})
    wide = {"corpus": [corpus], "strategy": [{"name": "sync"}],
            "delay": [{"name": "recorded", "scale": {"start": 0.5, "stop": 2.0, "num": 1000}}],
            "sweep": {"seeds": {"start": 0, "stop": 1999, "step": 1}}}
    with pytest.raises(ConfigError, match=f"the sweep has 2,000,000 trials .* more than sweep.max_trials = {MAX_TRIALS:,}"):
        plan_from_dict(wide)
    small = plan_from_dict({**wide, "sweep": {"seeds": [0, 1], "max_trials": 2000}})
    assert len(small.trials) == 2000
    with pytest.raises(ConfigError, match=r"stop: expected a finite number; got inf"):
        plan_from_dict({**wide, "sweep": {"seeds": {"start": 0, "stop": float("inf"), "step": 1}}})


def test_12_pool_workers_exit_when_the_sweeps_main_process_is_killed(tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    pid_file = tmp_path / "worker.pid"
    code = f"""
import os, time
from concurrent.futures import ProcessPoolExecutor
from cachesim.sweep.executors import _context, _worker_init

def task(path):
    open(path, "w").write(str(os.getpid()))
    time.sleep(600)

if __name__ == "__main__":
    pool = ProcessPoolExecutor(1, mp_context=_context(), initializer=_worker_init, initargs=(os.getpid(),))
    pool.submit(task, {str(pid_file)!r})
    time.sleep(600)
"""
    script = tmp_path / "main.py"
    script.write_text(code)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    main_proc = subprocess.Popen([sys.executable, str(script)], env=env)
    try:
        deadline = time.monotonic() + 120
        while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
            time.sleep(0.2)
        worker = int(pid_file.read_text())
        main_proc.send_signal(signal.SIGKILL)
        main_proc.wait(timeout=30)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                os.kill(worker, 0)
            except ProcessLookupError:
                break
            time.sleep(0.2)
        else:
            os.kill(worker, signal.SIGKILL)
            pytest.fail("the worker outlived the killed main process by 30 s")
    finally:
        if main_proc.poll() is None:
            main_proc.kill()


@pytest.mark.parametrize("text, message", [
    ("[" * 5000 + "]" * 5000, "JSON the reader refuses: maximum recursion depth exceeded"),
    ('{"bigrams": {}, "selection_rates": {"a": {"chosen": ' + "9" * 5000 + ', "total": 1, "rate": 1}}}',
     "JSON the reader refuses: Exceeds the limit (4300 digits)"),
])
def test_13_json_the_parser_refuses_is_an_error_naming_the_file(text: str, message: str, tmp_path: Path,
                                                                 capsys) -> None:
    from cachesim.prefill import Prefill

    f = tmp_path / "cache.json"
    f.write_text(text)
    assert main(["import-cache", str(f)]) == 2
    assert f"error: {f}: {message}" in capsys.readouterr().err
    with pytest.raises(Exception, match=re.escape(message)) as info:
        Prefill.load(f)
    assert type(info.value).__name__ == "CacheFileError"


def test_13_a_prefill_count_of_2_to_the_64_is_refused_not_a_crash(artifact: Path, tmp_path: Path, capsys) -> None:
    from cachesim.prefill import Prefill

    table = artifact / "tdw-cook" / "cook_cache_data.json"
    good = tmp_path / "pf.json"
    assert main(["import-cache", str(table), "--out", str(good)]) == 0
    doc = json.loads(good.read_text())
    doc["entries"][0]["count"] = 2 ** 64
    bad = tmp_path / "pf64.json"
    bad.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["replay", str(BUNDLED_MAT.parent.parent / "tdw-cook" / "gpt-5"), "--strategy", "agenticcache",
                 "--prefill", str(bad)]) == 2
    assert "/entries/0/count: count must be an integer between 0 and 1e+12" in capsys.readouterr().err
    with pytest.raises(Exception, match="count must be an integer between 0 and 1e"):
        Prefill.load(bad)


# -- 12 (part). A huge file is refused before it is read ---------------------------------------

_HUGE_COMMANDS = """
import contextlib, io, json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (6 * 2 ** 30, resource.RLIM_INFINITY))
from cachesim.cli import main
for command in json.loads(sys.argv[1]):
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        code = main(command)
    print(json.dumps([command[0], code, out.getvalue()]))
"""


def test_12_a_20_gb_file_is_refused_by_every_command_without_reading_it(tmp_path: Path) -> None:
    """Sparse 20 GB files (no disk used), one starting as MCAP and one not: every command names
    the file and exits non-zero, in a process whose address space is capped at 6 GiB, so that a
    whole read fails at once instead of paging."""
    import os
    import subprocess
    import sys

    commands, why = [], {}
    for name, head, reason in (("huge.mcap", MAGIC + b"\x01", "larger than a trace can be (at most 1,073,741,824 bytes"),
                               ("other.mcap", b"not a trace", "not an MCAP file (bad magic bytes)")):
        huge = tmp_path / name
        with open(huge, "wb") as f:
            f.write(head)
            f.truncate(20 * 2 ** 30)
        sweep = tmp_path / f"{name}.toml"
        sweep.write_text(f'[[corpus]]\ntraces = "{huge}"\n[[strategy]]\nname = "sync"\n')
        commands += [["validate", str(huge)], ["info", str(huge)], ["replay", str(huge), "--strategy", "agenticcache"],
                     ["locality", str(huge)], ["sweep", str(sweep), "--out", str(tmp_path / "out")]]
        why[str(huge)] = reason
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    done = subprocess.run([sys.executable, "-c", _HUGE_COMMANDS, json.dumps(commands)], capture_output=True,
                          text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    results = [json.loads(line) for line in done.stdout.splitlines()]
    assert [r[0] for r in results] == [c[0] for c in commands]
    for command, (_, code, text) in zip(commands, results, strict=True):
        huge = next(p for p in why if p in " ".join(command) or p in text)
        assert code != 0 and f"{huge}: " in text and why[huge] in text and "Traceback" not in text, (command, text)
    assert "21,474,836,480 bytes" in results[0][2]


# -- 12 (part). Replay preparation is linear in agents: the event flags, by one search ---------

@settings(max_examples=200, deadline=None)
@given(per_agent=st.lists(st.lists(st.tuples(st.integers(0, 30), st.integers(0, 10)), max_size=6), min_size=1,
                          max_size=6),
       events=st.lists(st.tuples(st.integers(0, 250), st.one_of(st.none(), st.integers(0, 5))), max_size=12))
def test_12_event_flags_equal_the_per_agent_scan(per_agent, events) -> None:
    """``EpisodeData``'s per-row event flags (one sorted search over all agents, which replaced a
    scan of every event per agent: quadratic in agents) equal the per-agent definition: an event
    aimed at the row's agent, or at none, in ``(start, next start]`` (last row: ``(start, end]``)."""
    from cachesim.episode_data import _event_after

    agent_of, start, end, lo, hi = [], [], [], [], []
    for a, rows in enumerate(per_agent):
        lo.append(len(agent_of))
        step = 0
        for gap, dur in rows:
            step += gap
            agent_of.append(a)
            start.append(step)
            end.append(step + dur)
            step += dur
        hi.append(len(agent_of))
    events = [(s, a if a is not None and a < len(per_agent) else None) for s, a in events]
    frame = pl.DataFrame({"step": [s for s, _ in events], "agent_idx": [a for _, a in events]},
                         schema={"step": pl.Int64, "agent_idx": pl.Int64})
    expected = []
    for r, a in enumerate(agent_of):
        until = start[r + 1] if r + 1 < hi[a] else end[r]
        expected.append(any(start[r] < s <= until for s, b in events if b is None or b == a))
    assert _event_after(frame, agent_of, lo, hi, start, end) == expected


# -- 13 (part). A wrong-typed argument to the Python API is a cachesim error naming it ----------

_API_CASES = [
    ("replay-episodes-None", lambda a, ep, p, t: a.replay(None, strategy="sync"), "episodes"),
    ("replay-episodes-int", lambda a, ep, p, t: a.replay(42, strategy="sync"), "episodes"),
    ("replay-episodes-list-with-int", lambda a, ep, p, t: a.replay([ep, 42], strategy="sync"), "episodes[1]"),
    ("replay-episodes-list-with-None", lambda a, ep, p, t: a.replay([None], strategy="sync"), "episodes[0]"),
    ("replay-episodes-dict", lambda a, ep, p, t: a.replay({"a": ep}, strategy="sync"), "episodes"),
    ("replay-strategy-int", lambda a, ep, p, t: a.replay(ep, strategy=42), "strategy"),
    ("replay-strategy-dict", lambda a, ep, p, t: a.replay(ep, strategy={"name": "sync"}), "strategy"),
    ("replay-strategy-delay-config", lambda a, ep, p, t: a.replay(ep, strategy=a.LognormalDelay()), "strategy"),
    ("replay-policy-strategy-config", lambda a, ep, p, t: a.replay(ep, policy=a.AgenticCacheStrategyConfig()), "policy"),
    ("replay-delay-None", lambda a, ep, p, t: a.replay(ep, strategy="sync", delay=None), "delay"),
    ("replay-delay-policy-config", lambda a, ep, p, t: a.replay(ep, strategy="sync", delay=a.AgenticCacheConfig()),
     "delay"),
    ("replay-seed-float", lambda a, ep, p, t: a.replay(ep, strategy="sync", seed=1.5), "seed"),
    ("replay-prefill-int", lambda a, ep, p, t: a.replay(ep, prefill=42), "prefill"),
    ("replay-prefill-list-with-int", lambda a, ep, p, t: a.replay(ep, prefill=[ep, 42]), "prefill[1]"),
    ("replay-prefill-dict", lambda a, ep, p, t: a.replay(ep, prefill={"a": 1}), "prefill"),
    ("replay-engine-str", lambda a, ep, p, t: a.replay(ep, strategy="sync", engine="world"), "engine"),
    ("replay-engine-dict", lambda a, ep, p, t: a.replay(ep, strategy="sync", engine={"blocking": "agent"}), "engine"),
    ("replay-prices-dict", lambda a, ep, p, t: a.replay(ep, strategy="sync", prices={"gpt-5": (1, 2)}), "prices"),
    ("replay-prices-str", lambda a, ep, p, t: a.replay(ep, strategy="sync", prices="p.json"), "prices"),
    ("replay-target-model-int", lambda a, ep, p, t: a.replay(ep, strategy="sync", target_model=5), "target_model"),
    ("replay-target-model-list", lambda a, ep, p, t: a.replay(ep, strategy="sync", target_model=["gpt-5"]),
     "target_model"),
    ("replay-record-events-str", lambda a, ep, p, t: a.replay(ep, strategy="sync", record_events="no"),
     "record_events"),
    ("replay-jit-str", lambda a, ep, p, t: a.replay(ep, strategy="sync", jit="no"), "jit"),
    ("replay-jit-int", lambda a, ep, p, t: a.replay(ep, strategy="sync", jit=2), "jit"),
    ("replay-many-lanes-None", lambda a, ep, p, t: a.replay_many(ep, None), "lanes"),
    ("replay-many-lanes-list-with-int", lambda a, ep, p, t: a.replay_many(ep, [42]), "lanes[0]"),
    ("replay-many-lanes-one-lane", lambda a, ep, p, t: a.replay_many(ep, a.plan_lane("sync")), "lanes"),
    ("plan-lane-warm-episode", lambda a, ep, p, t: a.plan_lane("agenticcache", warm=ep), "warm"),
    ("plan-lane-engine-str", lambda a, ep, p, t: a.plan_lane("sync", engine="agent"), "engine"),
    ("plan-lane-seed-str", lambda a, ep, p, t: a.plan_lane("sync", seed="0"), "seed"),
    ("strategy-config-int-field-str", lambda a, ep, p, t: a.AgenticCacheStrategyConfig(chain_max="5"), "chain_max"),
    ("strategy-config-float-field-str", lambda a, ep, p, t: a.AgenticCacheStrategyConfig(period_factor="2"),
     "period_factor"),
    ("strategy-config-bool-field-str", lambda a, ep, p, t: a.AgenticCacheStrategyConfig(updates="no"), "updates"),
    ("speculative-config-depth-str", lambda a, ep, p, t: a.SpeculativeConfig(depth="2"), "depth"),
    ("policy-config-order-str", lambda a, ep, p, t: a.AgenticCacheConfig(order="2"), "order"),
    ("policy-config-fields-str", lambda a, ep, p, t: a.AgenticCacheConfig(fields="held"), "fields"),
    ("policy-config-capacity-float", lambda a, ep, p, t: a.AgenticCacheConfig(capacity=2.5), "capacity"),
    ("delay-config-sigma-str", lambda a, ep, p, t: a.LognormalDelay(sigma="x"), "sigma"),
    ("delay-config-seconds-list", lambda a, ep, p, t: a.ConstantDelay(seconds=[1]), "seconds"),
    ("queue-config-slots-str", lambda a, ep, p, t: a.QueueDelay(slots="2"), "slots"),
    ("engine-config-undo-str", lambda a, ep, p, t: a.EngineConfig(undo_steps="1"), "undo_steps"),
    ("engine-config-record-events-str", lambda a, ep, p, t: a.EngineConfig(record_events="no"), "record_events"),
    ("read-episode-None", lambda a, ep, p, t: a.read_episode(None), "path"),
    ("read-episodes-int", lambda a, ep, p, t: list(a.read_episodes(42)), "paths"),
    ("read-episodes-list-with-None", lambda a, ep, p, t: list(a.read_episodes([p, None])), "paths[1]"),
    ("trace-writer-path-int", lambda a, ep, p, t: a.TraceWriter(42, a.make_info()), "path"),
    ("trace-writer-info-dict", lambda a, ep, p, t: a.TraceWriter(t / "w.mcap", {"benchmark": "x"}), "info"),
    ("field-spec-size-str", lambda a, ep, p, t: a.FieldSpec("x", "int", "2"), "size_bytes"),
    ("price-table-list", lambda a, ep, p, t: a.PriceTable([1, 2]), "prices"),
    ("price-table-with-prices-list", lambda a, ep, p, t: a.PriceTable.default().with_prices([("m", (1, 2))]), "extra"),
    ("price-table-load-None", lambda a, ep, p, t: a.PriceTable.load(None), "path"),
    ("prefill-load-int", lambda a, ep, p, t: a.Prefill.load(42), "path"),
    ("warm-start-int", lambda a, ep, p, t: a.resolve_warm_start(42, 2), "prefill"),
    ("warm-start-from-episodes-int", lambda a, ep, p, t: a.warm_start_from_episodes([42]), "episodes[0]"),
    ("run-sweep-None", lambda a, ep, p, t: a.run_sweep(None, t / "o"), "sweep"),
    ("load-sweep-int", lambda a, ep, p, t: a.load_sweep(42), "path"),
    ("plan-from-dict-str", lambda a, ep, p, t: a.plan_from_dict("x"), "doc"),
    ("read-results-int", lambda a, ep, p, t: a.read_results(42), "out"),
    ("synth-episodes-str", lambda a, ep, p, t: a.generate("tdw-mat", "gpt-5", "2", 0, t / "s"), "episodes"),
    ("synth-benchmark-int", lambda a, ep, p, t: a.generate(3, "gpt-5", 1, 0, t / "s"), "profile_name"),
    ("synth-seed-float", lambda a, ep, p, t: a.generate("tdw-mat", "gpt-5", 1, 0.5, t / "s"), "seed"),
    ("synth-out-None", lambda a, ep, p, t: a.generate("tdw-mat", "gpt-5", 1, 0, None), "out_dir"),
]
"""``(id, call(api, ep, path, tmp), the argument the message names)``: each call passes one
argument of the wrong type (None where one is required, an int for a str, a str for an int, a
list for a mapping, a mapping for a spec, an object of the wrong class, an Episode list with
something else in it, a config dataclass with a wrong-typed field). ``api`` holds the public
names (:func:`_api`), imported when the test runs, not when it is collected."""


_API_NAMES = {
    "cachesim": ("replay",),
    "cachesim.delay": ("ConstantDelay", "LognormalDelay", "QueueDelay"),
    "cachesim.engine": ("EngineConfig",),
    "cachesim.policies.agenticcache": ("AgenticCacheConfig",),
    "cachesim.prefill": ("Prefill",),
    "cachesim.pricing": ("PriceTable",),
    "cachesim.replay": ("plan_lane", "replay_many"),
    "cachesim.strategies.agenticcache": ("AgenticCacheStrategyConfig",),
    "cachesim.strategies.speculative": ("SpeculativeConfig",),
    "cachesim.sweep": ("load_sweep", "plan_from_dict", "read_results", "run_sweep"),
    "cachesim.synth.generator": ("generate",),
    "cachesim.trace": ("FieldSpec", "TraceWriter", "read_episode", "read_episodes"),
    "cachesim.warmstart": ("resolve_warm_start", "warm_start_from_episodes"),
    "tracefactory": ("make_info",),
}


def _api():  # noqa: ANN202 - a namespace of the public API
    import importlib
    import types

    return types.SimpleNamespace(**{name: getattr(importlib.import_module(module), name)
                                    for module, names in _API_NAMES.items() for name in names})


@pytest.fixture(scope="module")
def api_env(tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201 - (api, episode, its path)
    path = write_small(tmp_path_factory.mktemp("api") / "e0.mcap")
    api = _api()
    return api, api.read_episode(path), path


@pytest.mark.parametrize(("call", "argument"), [c[1:] for c in _API_CASES], ids=[c[0] for c in _API_CASES])
def test_13_a_wrong_typed_api_argument_is_a_cachesim_error_naming_it(call, argument: str, api_env,
                                                                     tmp_path: Path) -> None:
    from cachesim.errors import CachesimError

    with pytest.raises(CachesimError) as info:
        call(*api_env, tmp_path)
    message = str(info.value)
    assert re.search(rf"(^|[ '(]){re.escape(argument)}($|[:' ])", message), message
    assert "expected" in message or "must be" in message, message
    assert list(tmp_path.iterdir()) == []


# -- 13 (part). OS errors name the path; results parts reach the disk before they are named ------

def test_13_events_naming_a_folder_and_a_prefill_symlink_loop_are_errors(small: Path, tmp_path: Path,
                                                                         capsys) -> None:
    folder = tmp_path / "events-here"
    folder.mkdir()
    assert main(["replay", str(small), "--strategy", "sync", "--events", str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"--events {folder}: is a folder" in err and "Traceback" not in err
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    assert main(["replay", str(small), "--strategy", "agenticcache", "--prefill", str(loop)]) == 2
    err = capsys.readouterr().err
    assert f"error: {loop}: no such file or directory" in err and "RuntimeError" not in err


def test_13_a_results_part_is_fsynced_before_it_is_renamed(tmp_path: Path, monkeypatch) -> None:
    import os

    from cachesim.sweep import ResultStore

    synced: list[str] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real_fsync(fd)

    def replace(src, dst) -> None:  # noqa: ANN001
        if Path(dst).name.startswith("part-"):
            assert str(Path(src).resolve()) in synced, (src, synced)
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    part = ResultStore(tmp_path).write(pl.DataFrame({"trial_id": ["a"], "episode": [0], "x": [1.0]}))
    assert part.exists() and synced
