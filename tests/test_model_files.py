"""Planner models from TOML files (``--model-file``): what a file means, its errors (naming the
file and the key, exit 2), and ``replay``, ``synth`` and ``sweep`` using such a model, with the
same results for the same inputs and seed."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from cachesim.cli import main
from cachesim.errors import ConfigError
from cachesim.llm_models import MODELS, user_models
from cachesim.model_files import load_model_file, load_model_files, parse_model

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "my_model.toml"
GAME = REPO / "traces" / "tdw-game" / "gpt-5"

CLONE = """
name = "gpt-5-clone"
like = "gpt-5"
price_in_per_m = 1.25
price_out_per_m = 10.0
[latency.tdw]
median_s = 27.5
sigma = 0.25
ttft_s = 17.0
[latency.behavior]
median_s = 6.9
sigma = 0.2
ttft_s = 4.0
"""
"""gpt-5's preset under another name: it must replay exactly as gpt-5 does."""


@pytest.fixture(autouse=True)
def presets_only() -> Iterator[None]:
    """Each test starts and ends with the built-in presets only (a model file registers for the
    rest of the process)."""
    before = dict(MODELS)
    yield
    MODELS.clear()
    MODELS.update(before)


def _write(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_the_example_file_describes_its_model() -> None:
    m = load_model_file(EXAMPLE)
    mini = MODELS["gpt-5-mini"]
    assert (m.name, m.price_in_per_m, m.price_out_per_m, m.waste_rate) == ("my-model", 0.40, 1.60, 0.12)
    assert (m.latency["tdw"].median, m.latency["tdw"].sigma, m.ttft_s["tdw"]) == (12.0, 0.25, 7.0)
    assert (m.latency["behavior"].median, m.latency["behavior"].sigma, m.ttft_s["behavior"]) == (4.0, 0.20, 2.5)
    assert set(m.tokens) == set(mini.tokens)
    for key, c in m.tokens.items():
        assert c.input == mini.tokens[key].input
        assert c.output.median == pytest.approx(0.8 * mini.tokens[key].output.median)
        assert c.output.sigma == mini.tokens[key].output.sigma
    assert m.tpot_s("tdw") == pytest.approx((12.0 - 7.0) / (0.8 * mini.tokens_for("tdw")["plan"].output.median))
    assert m.cost_usd(1e6, 1e6) == pytest.approx(2.0)
    assert "my-model" not in MODELS          # loading alone registers nothing


def test_defaults_waste_rate_and_scales_from_like() -> None:
    doc = {"name": "x", "like": "gpt-5-nano", "price_in_per_m": 0, "price_out_per_m": 1,
           "latency": {f: {"median_s": 5, "sigma": 0.1, "ttft_s": 1} for f in ("tdw", "behavior")}}
    m = parse_model(doc)
    assert m.waste_rate == MODELS["gpt-5-nano"].waste_rate and m.tokens == MODELS["gpt-5-nano"].tokens


DELETE = object()
BAD = [
    ("name", DELETE, "name: missing"),
    ("name", "gpt-5", "name: 'gpt-5' is a built-in preset"),
    ("name", "", "name: expected a non-empty name"),
    ("like", "my-other", "like: expected the name of a built-in preset"),
    ("price_in_per_m", "0.4", "price_in_per_m: expected a number; got '0.4'"),
    ("price_out_per_m", -1, "price_out_per_m: must be >= 0; got -1"),
    ("waste_rate", 1.0, "waste_rate: must be in [0, 1)"),
    ("colour", "red", "colour: unknown key (known: name, like,"),
    ("latency.tdw.median_s", 0, "latency.tdw.median_s: must be > 0; got 0"),
    ("latency.tdw.median_ms", 5, "latency.tdw.median_ms: unknown key (known: median_s, sigma, ttft_s)"),
    ("latency.tdw.ttft_s", 12.0, "latency.tdw.ttft_s: must be below median_s (12)"),
    ("latency.behavior.sigma", True, "latency.behavior.sigma: expected a number; got True"),
    ("latency.behavior", DELETE, "latency.behavior: missing"),
    ("latency.gpu", {"median_s": 5}, "latency.gpu: unknown key (known: tdw, behavior)"),
    ("tokens.output_scale", 0, "tokens.output_scale: must be > 0; got 0"),
    ("tokens.scale", 2, "tokens.scale: unknown key (known: input_scale, output_scale)"),
    ("tokens", 2, "tokens: expected a table; got 2"),
]


def _toml(doc: dict, prefix: str = "") -> str:
    """A decoded model file written back (scalars and tables only, which is all it holds)."""
    def value(v: object) -> str:
        return "true" if v is True else "false" if v is False else json.dumps(v)

    lines = [f"{k} = {value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    tables = [f"\n[{prefix}{k}]\n" + _toml(v, f"{prefix}{k}.") for k, v in doc.items() if isinstance(v, dict)]
    return "\n".join(lines) + "\n" + "".join(tables)


def _example_with(key: str, v: object) -> str:
    """The example file with ``key`` (dotted) set to ``v``, or removed."""
    import copy
    import tomllib

    doc = copy.deepcopy(tomllib.loads(EXAMPLE.read_text(encoding="utf-8")))
    *parents, last = key.split(".")
    table = doc
    for k in parents:
        table = table[k]
    if v is DELETE:
        del table[last]
    else:
        table[last] = v
    return _toml(doc)


def test_the_writer_of_these_tests_round_trips_the_example() -> None:
    import tomllib

    text = EXAMPLE.read_text(encoding="utf-8")
    assert tomllib.loads(_toml(tomllib.loads(text))) == tomllib.loads(text)


@pytest.mark.parametrize(("key", "v", "message"), BAD, ids=[f"{k}={v!r}"[:40] for k, v, _ in BAD])
def test_a_bad_file_names_itself_and_the_key(tmp_path: Path, key: str, v: object, message: str) -> None:
    path = _write(tmp_path, _example_with(key, v), "bad_model.toml")
    with pytest.raises(ConfigError) as exc:
        load_model_files([path])
    assert str(exc.value).startswith(f"{path}: {message}"), str(exc.value)
    assert not user_models()


def test_unreadable_invalid_and_clashing_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.toml: cannot read the model file"):
        load_model_files([tmp_path / "nope.toml"])
    broken = _write(tmp_path, "name = \n", "broken.toml")
    with pytest.raises(ConfigError, match=r"broken\.toml: not valid TOML"):
        load_model_files([broken])
    second = _write(tmp_path, EXAMPLE.read_text(encoding="utf-8"), "again.toml")
    with pytest.raises(ConfigError, match=r"again\.toml: name: model 'my-model' is also defined by .*my_model\.toml"):
        load_model_files([EXAMPLE, second])
    assert not user_models()   # none of a bad set is registered


def test_cli_errors_exit_2_naming_file_and_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = _write(tmp_path, _example_with("latency.tdw.sigma", "wide"), "bad.toml")
    for argv in (["replay", str(GAME), "--strategy", "sync"], ["synth", "--benchmark", "tdw-game", "--out", str(tmp_path / "o")],
                 ["sweep", str(tmp_path / "s.toml"), "--dry-run"]):
        assert main([*argv, "--model-file", str(bad)]) == 2
        err = capsys.readouterr().err
        assert f"error: {bad}: latency.tdw.sigma: expected a number; got 'wide'" in err, err


def _replay_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict:
    assert main(["replay", str(GAME), "--strategy", "sync,agenticcache", "--prefill", str(GAME / "train"),
                 "--delay", "ttft+tpot", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_replay_with_a_file_model_is_deterministic_and_a_preset_clone_replays_as_the_preset(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    clone = _write(tmp_path, CLONE, "clone.toml")
    as_preset = _replay_json(capsys, "--model", "gpt-5")
    as_clone = _replay_json(capsys, "--model", "gpt-5-clone", "--model-file", str(clone))
    for s in ("sync", "agenticcache"):
        a, b = as_clone["strategies"][s], as_preset["strategies"][s]
        assert a.pop("config")["target_model"] == "gpt-5-clone" and b.pop("config")["target_model"] == "gpt-5"
        assert a == b

    mine = _replay_json(capsys, "--model", "my-model", "--model-file", str(EXAMPLE), "--seed", "3")
    again = _replay_json(capsys, "--model", "my-model", "--model-file", str(EXAMPLE), "--seed", "3")
    assert mine == again
    t, ref = mine["strategies"]["sync"], as_preset["strategies"]["sync"]
    assert t["latency_s"] < ref["latency_s"] and t["output_tokens"] < ref["output_tokens"]
    assert t["cost_usd"] == pytest.approx((t["input_tokens"] * 0.40 + t["output_tokens"] * 1.60) / 1e6)
    assert [g["model"] for g in mine["groups"]] == ["my-model", "my-model"]


def test_replay_of_an_unknown_model_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(GAME), "--strategy", "sync", "--model", "my-model"]) == 2
    assert "unknown model 'my-model'" in capsys.readouterr().err


def test_synth_writes_a_file_models_episodes_the_same_twice(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    def synth(out: Path) -> list[bytes]:
        assert main(["synth", "--benchmark", "tdw-game", "--model", "my-model", "--episodes", "2", "--seed", "1",
                     "--model-file", str(EXAMPLE), "--out", str(out)]) == 0
        return [p.read_bytes() for p in sorted(out.glob("*.mcap"))]

    first, second = synth(tmp_path / "a"), synth(tmp_path / "b")
    assert len(first) == 2 and first == second
    capsys.readouterr()
    from cachesim.trace import read_episode

    ep = read_episode(sorted((tmp_path / "a").glob("*.mcap"))[0])
    assert ep.info.planner_model == "my-model"
    MODELS.pop("my-model")
    # the traces name their planner: replaying them needs the file again
    assert main(["replay", str(tmp_path / "a"), "--strategy", "sync"]) == 2
    assert "no price for model 'my-model'" in (err := capsys.readouterr().err) and "--model-file" in err
    assert main(["replay", str(tmp_path / "a"), "--strategy", "sync", "--model-file", str(EXAMPLE), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["groups"][0]["model"] == "my-model"


SWEEP = """
[sweep]
target_model = ["my-model", "gpt-5"]
[[corpus]]
name = "game"
traces = ["{traces}"]
[[strategy]]
name = "sync"
[[delay]]
name = "lognormal"
"""


def test_sweep_workers_replay_a_file_model_and_its_ids_hash_the_file(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    from cachesim.sweep import load_sweep, read_results

    sweep = _write(tmp_path, SWEEP.format(traces=GAME), "s.toml")
    assert main(["sweep", str(sweep), "--dry-run"]) == 2
    assert "sweep.target_model: unknown model 'my-model'" in capsys.readouterr().err

    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "2", "--quiet",
                 "--model-file", str(EXAMPLE)]) == 0
    rows = read_results(out).sort("target_model", "episode")
    mine, gpt5 = (rows.filter(rows["target_model"] == m) for m in ("my-model", "gpt-5"))
    assert mine.height == gpt5.height == 5
    assert (mine["latency_s"] < gpt5["latency_s"]).all()
    ids = set(rows["trial_id"].to_list())

    single = tmp_path / "single"
    assert main(["sweep", str(sweep), "--out", str(single), "--workers", "1", "--quiet",
                 "--model-file", str(EXAMPLE)]) == 0
    again = read_results(single).sort("target_model", "episode")
    assert again.drop("elapsed_s", strict=False).equals(rows.drop("elapsed_s", strict=False))

    # the same numbers from a file of another name are the same trials; other numbers are others;
    # a sweep of the presets hashes no model
    renamed = _write(tmp_path, EXAMPLE.read_text(encoding="utf-8"), "renamed.toml")
    load_model_files([renamed])
    assert set(load_sweep(sweep).trial_ids()) == ids
    slower = _write(tmp_path, EXAMPLE.read_text(encoding="utf-8").replace("median_s = 12.0", "median_s = 13.0"),
                    "slower.toml")
    load_model_files([slower])
    assert set(load_sweep(sweep).trial_ids()).isdisjoint(ids)
    MODELS.pop("my-model")
    presets = _write(tmp_path, SWEEP.format(traces=GAME).replace('"my-model", ', ""), "p.toml")
    assert all("models" not in t.config for t in load_sweep(presets).trials)
