"""The prefill format: building from imported tables, merging, saving and validated loading,
and ``cachesim import-cache``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from cachesim.cachefiles import load_cache_file, parse_tdw_text
from cachesim.commands import import_cache
from cachesim.errors import CacheFileError, ConfigError
from cachesim.prefill import (
    STEP_FIELD,
    TDW_MAT_FIELD_MAP,
    ContextAlias,
    Prefill,
    SeedEntry,
    SelectionEntry,
    Source,
)

V4 = "tdw-mat/action_2gram_grouped_by_start_v4.txt"
ROBOTS = ("robot_arm", "robot_dog", "quadrotor")


def test_tdw_mat_v4_prefill(artifact: Path) -> None:
    p = Prefill.from_table(load_cache_file(artifact / V4))
    assert len(p.entries) == 35 and sum(e.count for e in p.entries) == 149
    e = next(e for e in p.entries if (e.prev, e.next) == ("explore", "go to"))
    assert e.role is None and e.count == 12 and not e.after_failure
    assert e.ranges == {"container": (0, 1), "held": (0, 1), "known_containers": (0, 2), "known_targets": (0, 0),
                        "rooms": (1, 5), "satisfied": (0, 9), STEP_FIELD: (63, 2783), "unexplored_rooms": (1, 5)}
    assert p.sources[0].format == "tdw-mat-text" and p.sources[0].field_map["action1@frame"] is None
    assert p.selection == () and p.aliases == ()


def test_field_map_override_and_conflict() -> None:
    text = "FROM: goto\nTotal transitions: 1\n  -> putin [1] (100%)\n    [rooms:1(min:0,max:2), steps:5(min:5,max:9)]\n"
    t = parse_tdw_text(text, "v1ish.txt")
    p = Prefill.from_table(t)
    assert (p.entries[0].prev, p.entries[0].next) == ("go to", "put into container")
    assert p.entries[0].ranges == {"rooms": (0, 2), STEP_FIELD: (5, 9)}
    mine = Prefill.from_table(t, field_map={"rooms": "rooms_seen", "steps": None}, plan_map={})
    assert (mine.entries[0].prev, mine.entries[0].ranges) == ("goto", {"rooms_seen": (0, 2)})
    both = text.replace("steps:5", "action2@frame:6(min:6,max:6), steps:5")
    with pytest.raises(ConfigError, match=r"fields 'action2@frame' and 'steps' both map to 'step'"):
        Prefill.from_table(parse_tdw_text(both, "x.txt"))
    assert TDW_MAT_FIELD_MAP["action2@frame"] == STEP_FIELD


def test_game_prefill_key_conventions(artifact: Path) -> None:
    p = Prefill.from_table(load_cache_file(artifact / "tdw-game/game_cache_data.json"))
    starts = [e for e in p.entries if e.prev is None]
    assert [(e.next, e.count) for e in starts] == [("pick_from_left_border_A", 2), ("pick_from_right_border_A", 2)]
    failed = [e for e in p.entries if e.after_failure]
    assert sum(e.count for e in failed) == 14 and {e.prev for e in failed} == {
        "pick_from_left_border", "place_on_right_border", "pick_from_right_border"}
    assert p.context_key(None, "pick_from_left_border_B") == "pick_from_left_border"
    assert p.context_key(None, "wait") == "wait"
    assert p.selection_for(None)["wait"] == SelectionEntry(None, "wait", 140, 38)


def test_behavior_robots_combine(artifact: Path) -> None:
    parts = [Prefill.from_table(load_cache_file(artifact / f"behavior-1k/cache_data_{r}.json")) for r in ROBOTS]
    p = Prefill.combine(parts)
    assert p.roles == ("quadrotor", "robot_arm", "robot_dog")
    assert len(p.entries) == sum(len(x.entries) for x in parts) == 5 + 15 + 9
    arm = p.entries_for("robot_arm")
    assert {(e.prev, e.next) for e in arm} == {(None, "grab_goal_subj"), ("grab_goal_subj", "put_drone_basket"),
                                               ("grab_goal_subj", "put_goal_obj"), ("put_drone_basket", "wait"),
                                               ("put_goal_obj", "wait")}
    start = next(e for e in arm if e.prev is None)
    assert start.ranges == {"goal_object_on_same_surface": (0, 0), "has_colocated_agent": (1, 1), "has_grabbed": (0, 0)}
    assert p.context_key("quadrotor", "takeoff_from_instruction") == "takeoff_from"
    assert p.context_key("robot_dog", "takeoff_from_instruction") == "takeoff_from_instruction"
    assert len(p.sources) == 3


def test_combine_merges_duplicates() -> None:
    a = Prefill((SeedEntry(None, "x", "y", 2, {"f": (0, 3), "g": (1, 1)}),), (SelectionEntry(None, "y", 4, 1),))
    b = Prefill((SeedEntry(None, "x", "y", 5, {"f": (2, 7)}), SeedEntry("r", "x", "y", 1)),
                (SelectionEntry(None, "y", 6, 2),))
    m = Prefill.combine([a, b])
    assert m.entries == (SeedEntry(None, "x", "y", 7, {"f": (0, 7)}), SeedEntry("r", "x", "y", 1))
    assert m.selection == (SelectionEntry(None, "y", 10, 3),)
    clash = Prefill((), aliases=(ContextAlias(None, "p_A", "q"),))
    with pytest.raises(ConfigError, match=r"'p_A' .* keyed as 'p' in one prefill and 'q' in another"):
        Prefill.combine([Prefill((), aliases=(ContextAlias(None, "p_A", "p"),)), clash])


def _sample() -> Prefill:
    return Prefill(
        entries=(SeedEntry(None, None, "a", 3, {"step": (0, 40), "held": (0, 1)}),
                 SeedEntry("helper", "a", "b", 2, {"x": (0.5, 1.5)}, after_failure=True)),
        selection=(SelectionEntry(None, "a", 10, 3),),
        aliases=(ContextAlias(None, "a_A", "a"),),
        sources=(Source("f.json", "combo-json", "tdw-game", None, "0" * 64, {"rooms": "rooms_seen"}),),
    )


def test_save_load_round_trip(tmp_path: Path) -> None:
    p = _sample()
    out = tmp_path / "sub" / "prefill.json"
    p.save(out)
    assert Prefill.load(out) == p
    first = out.read_bytes()
    p.save(out)
    assert out.read_bytes() == first
    assert sorted(x.name for x in out.parent.iterdir()) == ["prefill.json"]
    assert json.loads(first)["schema_version"] == 1


def test_artifact_prefills_round_trip(artifact: Path, tmp_path: Path) -> None:
    for name in (V4, "tdw-cook/cook_cache_data.json", "behavior-1k/cache_data_quadrotor.json"):
        p = Prefill.from_table(load_cache_file(artifact / name))
        p.save(tmp_path / "p.json")
        assert Prefill.load(tmp_path / "p.json") == p


def _broken(tmp_path: Path, edit: object) -> Path:
    obj = _sample().to_json()
    edit(obj)  # type: ignore[operator]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(obj, indent=2))
    return path


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda o: o.update(schema_version=2), r"line 2: /schema_version: schema_version 2 is not supported"),
        (lambda o: o.update(kind="other"), r"line 3: /kind: kind must be 'cachesim-prefill'"),
        (lambda o: o["entries"][0].update(count=-1), r"line 9: /entries/0/count: count must be an integer between 0 and 1e\+12; got -1"),
        (lambda o: o["entries"][0].update(count="3"), r"/entries/0/count: count must be an integer between 0 and 1e\+12; got '3'"),
        (lambda o: o["entries"][0]["ranges"].update(step=[5, 1]), r"line 11: /entries/0/ranges/step: range of 'step' has min 5 > max 1"),
        (lambda o: o["entries"][0]["ranges"].update(step=[5]), r"/entries/0/ranges/step: range of 'step' must be \[min, max\]"),
        (lambda o: o["entries"][0].update(colour="red"), r"/entries/0/colour: unknown key 'colour' in entry 0"),
        (lambda o: o["entries"][0].pop("next"), r"line 5: /entries/0: entry 0 has no 'next'"),
        (lambda o: o["entries"].append(dict(o["entries"][0])), r"/entries/2: entry None -> 'a' \(role None\) repeats entry 0"),
        (lambda o: o["selection"][0].update(confirmed=11), r"/selection/0: confirmed 11 exceeds candidates 10"),
        (lambda o: o.update(entries={}), r"line 4: /entries: 'entries' must be an array; got object"),
        (lambda o: o["entries"][1].update(after_failure="yes"), r"/entries/1/after_failure: after_failure must be true or false"),
    ],
)
def test_load_validation(tmp_path: Path, edit: object, pattern: str) -> None:
    with pytest.raises(CacheFileError, match=pattern):
        Prefill.load(_broken(tmp_path, edit))


def test_load_bad_files(tmp_path: Path) -> None:
    (tmp_path / "e.json").write_text("")
    with pytest.raises(CacheFileError, match=r"e\.json: empty file"):
        Prefill.load(tmp_path / "e.json")
    (tmp_path / "t.json").write_text('{"schema_version": 1,\n "entries": [')
    with pytest.raises(CacheFileError, match=r"t\.json: line 2: invalid JSON"):
        Prefill.load(tmp_path / "t.json")
    with pytest.raises(CacheFileError, match=r"<prefill>: /: prefill must be an object; got array"):
        Prefill.from_json([])


# -- the command -----------------------------------------------------------------------------


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    import_cache.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_import_cache_command(artifact: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    v2 = str(artifact / "tdw-mat/action_2gram_grouped_by_start_v2.txt")
    assert _run(["import-cache", v2]) == 0
    out = capsys.readouterr().out
    assert "1025 transitions, 37 entries, 7 from-keys" in out
    assert "go grasp target       231  put into container 119 (51.5%, 59.8%)" in out
    assert _run(["import-cache", v2, "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj == load_cache_file(v2).to_locality_json()
    robots = [str(artifact / f"behavior-1k/cache_data_{r}.json") for r in ROBOTS]
    target = tmp_path / "b1k.json"
    assert _run(["import-cache", *robots, "--json", "--out", str(target)]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert list(obj["groups"]) == robots
    assert Prefill.load(target).roles == ("quadrotor", "robot_arm", "robot_dog")
    assert _run(["import-cache", str(artifact / V4), "--out", str(target), "--map-field", "rooms=rooms_seen",
                 "--map-field", "action2@frame="]) == 0
    ranges = Prefill.load(target).entries[0].ranges
    assert "rooms_seen" in ranges and STEP_FIELD not in ranges and "held" in ranges and "rooms" not in ranges


def test_cli_entry_point(artifact: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from cachesim.cli import main
    from cachesim.commands import COMMANDS

    if "import_cache" not in COMMANDS:
        pytest.skip("'import_cache' is not yet listed in cachesim.commands.COMMANDS")
    assert main(["import-cache", str(artifact / V4)]) == 0
    assert "149 transitions" in capsys.readouterr().out
    (tmp_path / "bad.txt").write_text("FROM: a\n  → b [x]\n")
    assert main(["import-cache", str(tmp_path / "bad.txt")]) == 2
    assert "bad.txt: line 2: count must be a non-negative integer; got 'x'" in capsys.readouterr().err
