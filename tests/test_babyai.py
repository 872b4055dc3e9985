"""BabyAI recording (``cachesim record babyai``): real minigrid episodes planned by BabyAIBot.

Most tests need the optional ``minigrid`` package: they skip without it, except under CI
(``CI=true``), which installs the extras and must not skip them silently.
"""

from __future__ import annotations

import math
import os
import sys
from collections import Counter
from dataclasses import replace
from pathlib import Path

import pytest

from cachesim.cli import main
from cachesim.envs import INSTALL_HINT, MissingExtraError
from cachesim.envs.babyai import (
    BUNDLE_LEVELS,
    BabyAIConfig,
    bundle_babyai,
    check_level,
    episode_streams,
    error_rate_of,
    record_babyai,
)
from cachesim.envs.babyai_vocab import PLAN_TYPES
from cachesim.errors import ConfigError
from cachesim.trace import read_episode
from cachesim.trace.validate import validate_file

REPO = Path(__file__).resolve().parent.parent
DOOR_LEVEL = "BabyAI-KeyCorridorS3R1-v0"
ROOM_LEVEL = "BabyAI-GoToLocal-v0"
EPISODES = 4


@pytest.fixture(scope="module")
def minigrid() -> None:
    try:
        import minigrid  # noqa: F401
    except ImportError:
        if os.environ.get("CI") == "true":
            pytest.fail(f"minigrid is required when CI=true ({INSTALL_HINT})")
        pytest.skip(f"minigrid is not installed ({INSTALL_HINT})")


@pytest.fixture(scope="module")
def corpus(minigrid: None, tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Path]]:
    out = tmp_path_factory.mktemp("babyai")
    return {level: record_babyai(BabyAIConfig(level=level, episodes=EPISODES), out)
            for level in (DOOR_LEVEL, ROOM_LEVEL)}


def _bot_run(level: str, env_seed: int) -> tuple[bool, int]:
    """The bot on the bare environment, without the recorder: (success, steps)."""
    import gymnasium as gym
    from minigrid.utils.baby_ai_bot import BabyAIBot

    env = gym.make(level)
    env.reset(seed=env_seed)
    bot = BabyAIBot(env)
    while True:
        _, reward, terminated, truncated, _ = env.step(bot.replan())
        if terminated or truncated:
            return bool(terminated and reward > 0), int(env.unwrapped.step_count)


def test_episodes_are_valid_v1_traces(corpus: dict[str, list[Path]]) -> None:
    for level, paths in corpus.items():
        assert [p.name for p in paths] == [f"{level}-gpt-5-s0-e{k:03d}.mcap" for k in range(EPISODES)]
        for p in paths:
            assert validate_file(str(p)) == []
            ep = read_episode(p)
            assert ep.info.benchmark == level
            assert ep.info.plan_types == PLAN_TYPES
            assert [(a.id, a.role) for a in ep.info.agents] == [("bot", "babyai-bot")]
            assert ep.info.provenance["llm_calls"].startswith("simulated")


def test_success_steps_and_budget_are_the_environments(corpus: dict[str, list[Path]]) -> None:
    import gymnasium as gym

    for level, paths in corpus.items():
        for k, p in enumerate(paths):
            ep = read_episode(p)
            env_seed = episode_streams(level, 0, k)[0]
            assert ep.info.provenance["env_seed"] == env_seed
            env = gym.make(level)
            env.reset(seed=env_seed)
            assert ep.info.step_budget == env.unwrapped.max_steps
            success, steps = _bot_run(level, env_seed)
            d = ep.decisions
            assert ep.info.success == success
            assert d["end_step"][-1] == steps
            # plans tile the episode: each starts where the previous one ended
            assert d["step"][0] == 0
            assert d["step"][1:].to_list() == d["end_step"][:-1].to_list()
            if success:
                assert ep.info.subgoals_done == ep.info.subgoals_total >= 1
            assert d["subgoals_completed"].sum() == ep.info.subgoals_done


def test_state_metadata_follows_the_plans_effects(corpus: dict[str, list[Path]]) -> None:
    for paths in corpus.values():
        for p in paths:
            rows = read_episode(p).decisions.to_dicts()
            for row in rows:
                assert row["plan_type"] in row["available"]
                assert row["meta.step"] == row["step"]
            for prev, nxt in zip(rows, rows[1:], strict=False):
                if prev["outcome"] != "completed":
                    continue
                if prev["plan_type"] == "Pickup":
                    assert not prev["meta.carrying"] and nxt["meta.carrying"]
                if prev["plan_type"] == "Drop":
                    assert prev["meta.carrying"] and not nxt["meta.carrying"]
                if prev["plan_type"] == "Open":
                    assert nxt["meta.doors_opened"] == prev["meta.doors_opened"] + 1
                assert nxt["meta.objects_seen"] >= prev["meta.objects_seen"]


def test_one_simulated_call_per_decision_from_the_model_preset(corpus: dict[str, list[Path]]) -> None:
    from cachesim.llm_models import get_model

    lat = []
    for paths in corpus.values():
        for p in paths:
            ep = read_episode(p)
            calls, d = ep.llm_calls, ep.decisions
            assert calls["decision"].to_list() == d["index"].to_list()
            assert calls["step"].to_list() == d["step"].to_list()
            assert calls["plan"].to_list() == d["plan"].to_list()
            assert set(calls["model"]) == {"gpt-5"}
            assert calls["input_tokens"].min() > 100
            lat += calls["latency_s"].to_list()
    median = sorted(lat)[len(lat) // 2]
    preset = get_model("gpt-5").latency["behavior"]
    assert abs(math.log(median / preset.median)) < 3 * preset.sigma / math.sqrt(len(lat)) * 1.3


def test_token_estimate_is_characters_over_four(minigrid: None) -> None:
    from cachesim.envs.babyai_text import estimate_tokens

    assert [estimate_tokens(s) for s in ("", "abcd", "abcde", "x" * 400)] == [1, 1, 2, 100]


def test_plan_locality_on_a_door_level(corpus: dict[str, list[Path]]) -> None:
    bigrams: Counter[tuple[str, str]] = Counter()
    for p in corpus[DOOR_LEVEL]:
        seq = read_episode(p).plan_type_sequence("bot")
        bigrams.update(zip(seq, seq[1:], strict=False))
    after_go = {b: n for (a, b), n in bigrams.items() if a == "GoNextTo"}
    assert max(after_go, key=after_go.__getitem__) == "Open"
    assert after_go["Open"] / sum(after_go.values()) > 0.3
    assert bigrams[("Open", "GoNextTo")] + bigrams[("Open", "Explore")] > 0


def test_same_seed_same_bytes_other_seed_other_scenes(minigrid: None, tmp_path: Path) -> None:
    cfg = BabyAIConfig(level=DOOR_LEVEL, episodes=2, error_rate=0.3)
    a = record_babyai(cfg, tmp_path / "a")
    b = record_babyai(cfg, tmp_path / "b")
    assert [p.read_bytes() for p in a] == [p.read_bytes() for p in b]
    c = record_babyai(replace(cfg, seed=1), tmp_path / "c")
    assert read_episode(c[0]).info.provenance["env_seed"] != read_episode(a[0]).info.provenance["env_seed"]
    assert c[0].read_bytes() != a[0].read_bytes()


def test_models_share_scenes_and_differ_in_calls(minigrid: None, tmp_path: Path) -> None:
    big = read_episode(record_babyai(BabyAIConfig(level=DOOR_LEVEL, episodes=1), tmp_path)[0])
    nano = read_episode(record_babyai(BabyAIConfig(level=DOOR_LEVEL, episodes=1, model="gpt-5-nano"), tmp_path)[0])
    assert big.decisions.drop("plan_type_id").equals(nano.decisions.drop("plan_type_id"))
    assert big.llm_calls["latency_s"].mean() > nano.llm_calls["latency_s"].mean()


def test_degraded_answers_are_wrong_plans_before_the_bots(minigrid: None, tmp_path: Path) -> None:
    assert error_rate_of("gpt-5") < error_rate_of("gpt-5-mini") < error_rate_of("gpt-5-nano")
    clean = BabyAIConfig(level=DOOR_LEVEL, episodes=2)
    true_eps = [read_episode(p) for p in record_babyai(clean, tmp_path / "clean")]
    bad_eps = [read_episode(p) for p in record_babyai(replace(clean, error_rate=0.4), tmp_path / "bad")]
    n_wrong = 0
    for true_ep, bad_ep in zip(true_eps, bad_eps, strict=True):
        wrong = bad_ep.info.provenance["wrong_answers"]
        n_wrong += wrong
        truth = true_ep.decisions.select("plan", "plan_type", "outcome").rows()
        rows = bad_ep.decisions.to_dicts()
        assert len(rows) == len(truth) + wrong  # no truncation at this level's budget
        k, extra, idle = 0, [], 0
        for r in rows:
            if k < len(truth) and (r["plan"], r["plan_type"], r["outcome"]) == truth[k]:
                k += 1
            else:
                extra.append(r)
                idle += r["end_step"] - r["step"]
        assert k == len(truth) and len(extra) == wrong
        assert all(r["outcome"] in ("failed", "canceled") and 1 <= r["end_step"] - r["step"] <= 3 for r in extra)
        assert bad_ep.info.success == true_ep.info.success
        assert rows[-1]["end_step"] == true_ep.decisions["end_step"][-1] + idle
        assert bad_ep.llm_calls.height == len(rows)
        assert validate_file(str(bad_ep.path)) == []
    assert n_wrong > 0


def test_unknown_level_lists_valid_names(minigrid: None) -> None:
    with pytest.raises(ConfigError, match=r"unknown BabyAI level 'BabyAI-BossLevl-v0'; did you mean "
                                          r"'BabyAI-BossLevel-v0'.*BabyAI-GoToLocal-v0.*--list-levels"):
        check_level("BabyAI-BossLevl-v0")
    with pytest.raises(ConfigError, match=r"unknown BabyAI level 'MiniGrid-Empty-5x5-v0'"):
        record_babyai(BabyAIConfig(level="MiniGrid-Empty-5x5-v0", episodes=1), "unused")


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match=r"error_rate must be in \[0, 1\); got 1.0"):
        BabyAIConfig(error_rate=1.0)
    with pytest.raises(ConfigError, match=r"no latency family 'vision'"):
        BabyAIConfig(latency_family="vision")
    with pytest.raises(ConfigError, match=r"unknown model 'gpt-9'"):
        BabyAIConfig(model="gpt-9")


def test_cli_records_lists_and_rejects(minigrid: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["record", "babyai", "--level", ROOM_LEVEL, "--level", DOOR_LEVEL, "--episodes", "1",
                 "--error-rate", "model", "--model", "gpt-5-nano", "--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.glob("*.mcap"))
    assert names == [f"{ROOM_LEVEL}-gpt-5-nano-s0-e000.mcap", f"{DOOR_LEVEL}-gpt-5-nano-s0-e000.mcap"]
    assert read_episode(tmp_path / names[0]).info.provenance["error_rate"] == error_rate_of("gpt-5-nano")
    capsys.readouterr()
    assert main(["record", "babyai", "--list-levels"]) == 0
    listed = capsys.readouterr().out.split()
    assert len(listed) > 50 and "BabyAI-BossLevel-v0" in listed
    assert main(["record", "babyai", "--level", "BabyAI-Nope-v0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown BabyAI level 'BabyAI-Nope-v0'" in err and "BabyAI-BossLevel-v0" in err
    assert main(["record", "babyai", "--level", ROOM_LEVEL, "--error-rate", "often", "--out", str(tmp_path)]) == 2
    assert "--error-rate must be a number" in capsys.readouterr().err


def test_without_minigrid_the_command_says_how_to_install(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "minigrid", None)
    assert main(["record", "babyai", "--episodes", "1", "--out", str(tmp_path)]) == 2
    assert f"install the optional extra: {INSTALL_HINT}" in capsys.readouterr().err
    with pytest.raises(MissingExtraError, match=r"needs the 'minigrid' package"):
        record_babyai(BabyAIConfig(episodes=1), tmp_path)
    assert not list(tmp_path.iterdir())


def test_the_install_hint_works_from_a_checkout() -> None:
    """cachesim is not on PyPI: the hint installs the checkout with an extra it declares."""
    import tomllib

    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert INSTALL_HINT == "pip install -e '.[envs]'" and "envs" in extras
    assert any(d.startswith("minigrid") for d in extras["envs"])


def test_the_envs_extra_pins_what_the_bundled_traces_were_recorded_with() -> None:
    """Each trace's provenance records the minigrid and gymnasium versions, so `make traces`
    (which installs the envs extra) rewrites traces/babyai bit-identically only if the extra pins
    exactly those versions: a change to either side must change the other."""
    import tomllib

    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    pins = dict(d.split("==") for d in extras["envs"])
    assert set(pins) == {"minigrid", "gymnasium"}, extras["envs"]
    files = sorted((REPO / "traces" / "babyai").glob("*.mcap"))
    assert files
    for f in files:
        prov = read_episode(f).info.provenance
        assert {k: prov[f"{k}_version"] for k in pins} == pins, f.name


def test_bundle_is_small_and_bit_identical(minigrid: None, tmp_path: Path) -> None:
    first = bundle_babyai(tmp_path / "a")
    second = bundle_babyai(tmp_path / "b")
    assert {p.parent.name for p in first} == {"a"}
    assert [p.read_bytes() for p in first] == [p.read_bytes() for p in second]
    assert (tmp_path / "a" / "README.md").read_bytes() == (tmp_path / "b" / "README.md").read_bytes()
    assert {read_episode(p).info.benchmark for p in first} == set(BUNDLE_LEVELS)
    assert sum(p.stat().st_size for p in first) < 1_000_000
    (tmp_path / "a" / "stale.mcap").write_bytes(b"old")
    bundle_babyai(tmp_path / "a")
    assert not (tmp_path / "a" / "stale.mcap").exists()


def test_bundled_corpus_matches_a_fresh_recording(minigrid: None, tmp_path: Path) -> None:
    import importlib.metadata

    bundled = REPO / "traces" / "babyai"
    files = sorted(bundled.glob("*.mcap"))
    if not files:
        pytest.fail(f"no bundled BabyAI traces in {bundled}; run `make traces`")
    prov = read_episode(files[0]).info.provenance
    installed = {k: importlib.metadata.version(k.removesuffix("_version"))
                 for k in ("minigrid_version", "gymnasium_version")}
    if any(prov[k] != v for k, v in installed.items()):
        recorded = {k: prov[k] for k in installed}
        msg = (f"the bundled traces were recorded with {recorded}, installed {installed}: the bytes differ in "
               f"those provenance strings (`{INSTALL_HINT}` installs the pinned versions)")
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    fresh = sorted(bundle_babyai(tmp_path))
    assert [p.name for p in fresh] == [p.name for p in files]
    for new, old in zip(fresh, files, strict=True):
        assert new.read_bytes() == old.read_bytes(), f"{old.name} differs from a fresh recording"
