"""Issue #13, "Reliability": every defect it lists, pinned by a test that fails without its fix.

Each test names the item it pins. The crafted files are small and built here (or by
:mod:`tracefactory`), so the whole module runs in seconds.
"""

from __future__ import annotations

import io
import json
import struct
import warnings
from pathlib import Path

import polars as pl
import pytest
from tracefactory import write_small

from cachesim.cli import EXIT_BROKEN_PIPE, main
from cachesim.errors import REQUIRE_CRC_ENV, TraceError, UncheckedTraceWarning
from cachesim.trace.records import MAGIC, read_contents
from cachesim.trace.summary import summarize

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
