"""``cachesim import-log``: agent logs in, validated traces out (issue 14).

The AgenticCache run folders are built here from Python in the exact layout of
``shared/artifact/LOGS.md`` (file names, keys and text formats of its sections 2-4), with
LOGS.md's constructed examples as the records.
"""

from __future__ import annotations

import ast
import base64
import io
import json
import re
from pathlib import Path

import polars as pl
import pytest
from mcap.reader import make_reader

import cachesim
from cachesim.cli import main
from cachesim.errors import ConfigError
from cachesim.importers.decision_log import load_mapping
from cachesim.importers.model import LatencyRule, spread_us
from cachesim.trace import read_episode
from cachesim.trace.summary import summarize
from cachesim.trace.validate import validate_file

LM = "gpt-5-2025-08-07"
SEP = "=" * 80


def _jsonl(path: Path, records: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


def _json(path: Path, obj: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=4))


# -- CoELA / TDW-MAT (LOGS.md 2.1-2.5, 2.9) --------------------------------------------------

def _plan(frame: int, kind: str, plan: str, menu: int = 4, **meta: int) -> dict:
    rec = {"agent_id": 0, "frame": frame, "step": frame // 7 + 1, "selected_plan": plan, "selected_type": kind,
           "available_plans": ["send a message to my teammate", "go to <Kitchen> (3000)",
                               "explore current room <Livingroom> (1000)", "go grasp target object <apple> (4567)"][:menu],
           "available_types": ["sendmessage", "goto", "explore", "gograsp_target"][:menu], "num_available": menu,
           "rooms_explored_all": 0, "rooms_explored_part": 1, "current_room": "<Livingroom> (1000)", "held_count": 0,
           "container_held": 0, "satisfied_count": 0, "known_targets_count": 0, "known_containers_count": 0,
           "oppo_last_room": None, "total_rooms": 3, "unexplored_rooms": 2, "target_in_plan": None,
           "prev_plan_completed": None}
    rec.update(meta)
    return rec


def _token_block(agent: int, tin: int, tout: int) -> str:
    return f"LM: {LM}\nAgent: {agent}\nInput tokens: {tin}\nOutput tokens: {tout}\nTotal tokens: {tin + tout}\n{SEP}\n\n"


def coela_run(root: Path) -> Path:
    """A baseline run with episodes 0 (8/10 delivered, ran to 3000 frames) and 5 (all
    delivered); agent 0 sends one message in episode 0 (two calls for that decision)."""
    run = root / "results" / "baseline" / f"LMs-{LM}" / "run_1_test_2"
    eps = {
        "0": ({"finish": 8, "total": 10, "time_elapsed": 2711.6},
              [_plan(0, "explore", "explore current room <Livingroom> (1000)"),
               _plan(412, "sendmessage", 'send a message: "I am in the living room"'),
               _plan(900, "gograsp_target", "go grasp target object <apple> (4567)", known_targets_count=1)],
              [_plan(0, "goto", "go to <Kitchen> (3000)"), _plan(650, "wait", "[wait]", menu=0)]),
        "5": ({"finish": 10, "total": 10, "time_elapsed": 1950.2},
              [_plan(0, "goto", "go to <Kitchen> (3000)"), _plan(300, "explore", "explore current room <Kitchen> (3000)")],
              [_plan(0, "explore", "explore current room <Livingroom> (1000)")]),
    }
    _json(run / "eval_result.json", {"episode_results": {k: v[0] for k, v in eps.items()}, "avg_finish": 0.9,
                                     "episode_times": {k: v[0]["time_elapsed"] for k, v in eps.items()},
                                     "avg_episode_time": 2330.9})
    tokens = {0: "", 1: ""}
    for ep, (result, a0, a1) in eps.items():
        _json(run / ep / "result_episode.json", result)
        (run / ep / "action_log.log").write_text("")
        for agent, recs in ((0, a0), (1, a1)):
            for r in recs:
                r["agent_id"] = agent
            _jsonl(run / ep / f"plan_sequence_agent_{agent}.jsonl", recs)
            for r in recs:
                if r["num_available"]:
                    tokens[agent] += _token_block(agent, 2874, 903)
                if r["selected_type"] == "sendmessage":
                    tokens[agent] += _token_block(agent, 1500, 97)
    for agent, text in tokens.items():
        (run / "LLM").mkdir(exist_ok=True)
        (run / "LLM" / f"token_usage_agent_{agent}.txt").write_text(text)
    return run


def _import(tmp_path: Path, *sources: Path, extra: tuple[str, ...] = ()) -> int:
    return main(["import-log", *map(str, sources), "--out", str(tmp_path / "out"), *extra])


def test_coela_run_imports_to_valid_traces_that_replay(tmp_path, capsys):
    run = coela_run(tmp_path / "logs")
    assert _import(tmp_path, tmp_path / "logs") == 0
    printed = capsys.readouterr().out
    assert "TDW-MAT (CoELA) baseline run, agents 0, 1, 2 episodes" in printed
    assert "assumed (also in each trace's provenance)" in printed and "output-tokens" in printed
    files = sorted((tmp_path / "out").glob("*.mcap"))
    assert [f.name for f in files] == ["tdw-mat-gpt-5-baseline-run_1_test_2-e0.mcap",
                                       "tdw-mat-gpt-5-baseline-run_1_test_2-e5.mcap"]
    assert all(validate_file(str(f)) == [] for f in files)
    assert main(["validate", str(tmp_path / "out")]) == 0
    ep = read_episode(files[0])
    info = ep.info
    assert (info.benchmark, info.loop_model, info.planner_model, info.success_rule) == ("tdw-mat", "coela", "gpt-5", "fraction")
    assert (info.subgoals_done, info.subgoals_total, info.success, info.end_step) == (8, 10, False, 3000)
    # the measured wall time is the sync wall clock exactly: frames x 0.1 s plus the spread calls
    assert info.wall_clock_us == round(2711.6 * 1e6)
    assert ep.decisions.height == 5
    calls = ep.llm_calls
    assert calls.height == 5 and calls["purpose"].to_list().count("message") == 1  # the [wait] made no call
    lat = dict(zip(calls["output_tokens"].to_list(), calls["latency_s"].to_list(), strict=False))
    assert lat[903] / lat[97] == pytest.approx(903 / 97, rel=1e-5)  # spread by output tokens
    a0 = ep.decisions.filter(ep.decisions["agent"] == "0")
    assert a0["end_step"].to_list() == [412, 900, 3000]
    assert a0["outcome"].to_list() == ["completed", "completed", "canceled"]
    prov = info.provenance
    assert prov["importer"] == "cachesim import-log" and prov["format"] == "agenticcache-coela"
    assert any("seconds_per_step 0.1" in a for a in prov["assumptions"])
    assert prov["source"] == str(run) and str(run / "0" / "result_episode.json") in prov["files"]
    r = cachesim.replay(str(tmp_path / "out"), strategy="sync", delay="recorded", seed=0, jit=False)
    assert r.totals["latency_s"] == pytest.approx(2711.6 + 1950.2, rel=1e-6)


def test_imported_trace_opens_in_a_plain_mcap_reader(tmp_path):
    coela_run(tmp_path / "logs")
    assert _import(tmp_path, tmp_path / "logs") == 0
    path = next((tmp_path / "out").glob("*e5.mcap"))
    with path.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "cachesim"
        topics = sorted({ch.topic for _, ch, _ in reader.iter_messages()})
    assert topics == ["/decisions/0", "/decisions/1", "/llm_calls/0", "/llm_calls/1"]


def test_coela_resumed_run_is_refused_naming_the_token_file(tmp_path, capsys):
    run = coela_run(tmp_path / "logs")
    tok = run / "LLM" / "token_usage_agent_1.txt"
    tok.write_text(tok.read_text() + _token_block(1, 10, 10))
    assert _import(tmp_path, run) == 1
    out = capsys.readouterr().out
    assert f"refused: {tok}: 3 calls in the file, but the decision logs of its 2 episodes account for 2" in out
    assert not list((tmp_path / "out").glob("*.mcap"))


# -- COMBO / TDW-COOK (LOGS.md 3.1-3.5, 3.10) ------------------------------------------------

def _cook(ep: int, step: int, agent: int, action: str, ok: bool = True, hand: str | None = None) -> dict:
    return {"episode": ep, "step": step, "agent_id": agent, "prev_action": "wait", "prev_action_success": ok,
            "selected_action": action, "available_actions": [action, "wait"], "progress": 1, "object_in_hand": hand,
            "my_recipe_remaining": ["onion_slice"], "opp_recipe_full": ["burger_bottom"], "my_next_needed": "onion_slice",
            "opp_next_needed": "burger_bottom", "selected_item": None, "selected_is_my_next": False,
            "selected_is_opp_next": False, "selected_in_my_recipe": False, "selected_in_opp_recipe": False}


def combo_run(root: Path, bad_line_in_ep: str | None = None) -> Path:
    """Cook episodes 4 and 6 of two agents; agent 1's call at episode 4 step 2 errored (chat log
    error entry, no token triplet), and agent 0's step-2 action was rejected at step 3."""
    run = root / "results" / "baseline" / "cook" / "gpt5"
    eps = {"4": [[_cook(4, 1, 0, "pick up the whole_onion from the private region"),
                  _cook(4, 2, 0, "place the whole_onion onto the cutting board", hand="whole_onion"),
                  _cook(4, 3, 0, "cut the whole_onion", ok=False)],
                 [_cook(4, 1, 1, "wait"), _cook(4, 2, 1, "wait"), _cook(4, 3, 1, "place the burger_bottom onto the plate")]],
           "6": [[_cook(6, 1, 0, "wait")], [_cook(6, 1, 1, "pick up the tomato_slice from the cutting board")]]}
    if bad_line_in_ep:
        eps[bad_line_in_ep][0][0]["selected_action"] = "juggle the onion"
    _json(run / "eval_result.json", {"avg_succ": 0.5, "avg_succ_steps": float("nan"),
                                     "episode_results": {"4": {"success": True, "steps": 3, "time": 1412.8},
                                                         "6": {"success": False, "steps": 1, "time": 95.0}}})
    chat = {0: "", 1: ""}
    tokens = {0: "", 1: ""}
    for ep, agents in eps.items():
        _json(run / ep / "result_episode.json", {"success": ep == "4", "steps": len(agents[0]),
                                                 "time": 1412.8 if ep == "4" else 95.0})
        _json(run / ep / "metadata.json", [])
        _json(run / ep / "recipe.json", [["burger_bottom"], ["onion_slice"]])
        for agent, recs in enumerate(agents):
            _jsonl(run / ep / f"{agent}_trace.jsonl", recs)
            for r in recs:
                chat[agent] += (f"Agent {agent}: ✅ SUCCESS wait\n######Episode {ep}/Step {r['step'] - 1}######\n"
                                f"Base Prompt Episode {ep} #{r['step']}: \n... A. {r['selected_action']}\nB. wait ...\n")
                if (ep, agent, r["step"]) == ("4", 1, 2):
                    chat[agent] += f"\n{SEP}\nERROR at OpenAI API call:\nTimeout: read timed out\n{SEP}\n"
                else:
                    chat[agent] += f"Responses Episode {ep} #{r['step']}: \n... Next action: A\n"
                    tokens[agent] += "Input tokens: 1422\nOutput tokens: 655\nTotal tokens: 2077\n"
    for agent in (0, 1):
        d = run / "cook" / LM
        d.mkdir(parents=True, exist_ok=True)
        (d / f"{agent}_token_usage.jsonl").write_text(tokens[agent])
        (d / f"{agent}_chat.jsonl").write_text(chat[agent])
    return run


def test_combo_cook_run_imports(tmp_path, capsys):
    run = combo_run(tmp_path / "logs")
    assert _import(tmp_path, run) == 0
    out = capsys.readouterr().out
    assert "TDW-COOK (COMBO) baseline run" in out and "1 decisions have no call" in out
    path = next((tmp_path / "out").glob("*e4.mcap"))
    assert validate_file(str(path)) == []
    ep = read_episode(path)
    assert (ep.info.benchmark, ep.info.loop_model, ep.info.end_step, ep.info.success) == ("tdw-cook", "combo", 3, True)
    assert ep.info.wall_clock_us == round(1412.8 * 1e6)
    d0 = ep.decisions.filter(ep.decisions["agent"] == "0")
    assert d0["plan_type"].to_list() == ["pick_from_private_region", "place_on_cutting_board", "cut"]
    assert d0["outcome"].to_list() == ["completed", "failed", "completed"]
    assert d0["meta.holding"].to_list() == [False, True, False]
    assert ep.llm_calls.height == 5  # six decisions, one errored call
    assert ep.llm_calls.filter(ep.llm_calls["agent"] == "1")["step"].to_list() == [0, 2]


def test_a_bad_record_refuses_only_its_episode_naming_file_line_field(tmp_path, capsys):
    run = combo_run(tmp_path / "logs", bad_line_in_ep="6")
    assert _import(tmp_path, run) == 1
    out = capsys.readouterr().out
    assert (f"refused: {run / '6' / '0_trace.jsonl'}: line 1: field 'selected_action': 'juggle the onion' is none "
            "of the cook action formats") in out
    assert [p.name.rsplit("-", 1)[1] for p in (tmp_path / "out").glob("*.mcap")] == ["e4.mcap"]


# -- COHERENT / BEHAVIOR-1K (LOGS.md 4.1-4.5, 4.8) -------------------------------------------

def coherent_run(root: Path) -> Path:
    """env0, task 4: three steps; the oracle addresses the robot dog, the quadrotor, the dog."""
    run = root / "results" / "baseline" / LM / "env0"
    _json(run / "eval_result.json", {
        "branch": "baseline", "model": LM, "env": "env0", "avg_succ": 1.0, "avg_succ_steps": 3.0,
        "episode_results": {"4": {"task_name": "MultiAgent_4", "success": True, "steps": 3, "oracle_count": 3,
                                  "gt_steps": [2], "time": 31.7}}})
    ep = run / "episode_4"
    dog = [{"step": s, "action": a, "current_room": "<kitchen>(6)", "last_instruction": "Hello <robot dog>(23): ...",
            "unsatisfied": {}, "num_available_actions": 2, "available_actions": [a, "[wait]"],
            "grabbed_object": g, "reachable_objects": [], "agents_in_room": [], "agents_near_target": []}
           for s, a, g in ((0, "[movetowards] <fridge>(14)", None), (2, "[grab] <cup>(19)", None))]
    quad = [{"step": 1, "action": "[wait]", "current_room": None, "last_instruction": None, "unsatisfied": {},
             "num_available_actions": 1, "available_actions": ["[wait]"], "state": ["LAND"], "on_surface": None,
             "above_surface": None, "basket_id": 7, "basket_contents": ["<apple>(3)"], "agents_on_land_surface": []}]
    _jsonl(ep / "agent_robot_dog_23.jsonl", dog)
    _jsonl(ep / "agent_quadrotor_22.jsonl", quad)
    _jsonl(ep / "timeline.jsonl", [
        {"task_id": 4, "env_id": 0, "task_name": "MultiAgent_4", "gt_steps": 2, "task_goal": {}, "goal_instruction": "",
         "step": s + 1, "subgoal": f"Hello <{who}>({node}): please ...", "agent_ids": "<built-in function id>",
         "actions": None, "agent_messages": None, "satisfied": [], "unsatisfied": {}}
        for s, who, node in ((0, "robot dog", 23), (1, "quadrotor", 22), (2, "robot dog", 23))])
    (run / f"oracle_{LM}_token.txt").write_text("INPUT: 3121, OUTPUT: 1402, TOTAL: 4523\n" * 3)
    (run / f"robot dog_23_{LM}_token.txt").write_text("INPUT: 900, OUTPUT: 300, TOTAL: 1200\n" * 2)
    (run / f"quadrotor_22_{LM}_token.txt").write_text("INPUT: 800, OUTPUT: 100, TOTAL: 900\n")
    for name in ("run_log.txt", "env0.txt", f"oracle_{LM}_log.txt"):
        (run / name).write_text("")
    return run


def test_coherent_env_run_imports_with_oracle_calls(tmp_path, capsys):
    run = coherent_run(tmp_path / "logs")
    assert _import(tmp_path, run) == 0
    assert "BEHAVIOR-1K (COHERENT) baseline env run env0" in capsys.readouterr().out
    path = next((tmp_path / "out").glob("*.mcap"))
    assert validate_file(str(path)) == []
    ep = read_episode(path)
    assert (ep.info.benchmark, ep.info.loop_model, ep.info.step_budget) == ("behavior-1k", "coherent", 4)
    assert {a.id: a.role for a in ep.info.agents} == {"quadrotor_22": "quadrotor", "robot_dog_23": "robot_dog"}
    calls = ep.llm_calls.sort(["step", "purpose"])
    assert calls["purpose"].to_list().count("oracle") == 3
    oracle = calls.filter(calls["purpose"] == "oracle")
    assert oracle["agent"].to_list() == ["robot_dog_23", "quadrotor_22", "robot_dog_23"]
    assert oracle["decision"].to_list() == [0, 0, 1]
    quad = ep.decisions.filter(ep.decisions["agent"] == "quadrotor_22")
    assert quad["meta.landed"].to_list() == [True] and quad["meta.basket_items"].to_list() == [1]
    assert quad["productive"].to_list() == [False]  # a wait


# -- shared rules ----------------------------------------------------------------------------

def test_existing_file_is_overwritten_only_if_it_is_an_earlier_import(tmp_path, capsys):
    coherent_run(tmp_path / "logs")
    assert _import(tmp_path, tmp_path / "logs") == 0
    path = next((tmp_path / "out").glob("*.mcap"))
    assert _import(tmp_path, tmp_path / "logs", extra=("--latency", "equal")) == 0  # an earlier import: replaced
    assert any("by equal" in a for a in summarize(str(path)).info.provenance["assumptions"])
    path.write_bytes(b"someone's own file")
    capsys.readouterr()
    assert _import(tmp_path, tmp_path / "logs") == 1
    assert "exists and is not an earlier import; not overwritten" in capsys.readouterr().out
    assert path.read_bytes() == b"someone's own file"
    assert [p.name for p in (tmp_path / "out").iterdir()] == [path.name]  # no temporary file left


def test_too_large_seconds_per_step_is_refused_naming_the_wall_time_field(tmp_path, capsys):
    run = coherent_run(tmp_path / "logs")
    assert _import(tmp_path, run, extra=("--seconds-per-step", "20")) == 1
    assert (f"{run / 'eval_result.json'}: field 'episode_results.4.time': measured wall time 31.7 s is less than "
            "the environment time (3 steps x 20 s per step)") in capsys.readouterr().out


def test_spread_is_exact_in_microseconds_and_rules_parse():
    assert spread_us(10, [1, 1, 1]) == [4, 3, 3]
    assert sum(spread_us(123_456_789, [903, 97, 5, 0])) == 123_456_789
    assert LatencyRule.parse("ttft+tpot:ttft=4,tpot=0.01") == LatencyRule("ttft+tpot", 4.0, 0.01)
    with pytest.raises(ConfigError, match="needs both ttft= and tpot="):
        LatencyRule.parse("ttft+tpot:ttft=4")
    with pytest.raises(ConfigError, match=r"--latency must be one of .*; got 'lognormal'"):
        LatencyRule.parse("lognormal")


def test_unknown_source_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert _import(tmp_path, tmp_path / "empty") == 2
    assert "no run folder of a known format found" in capsys.readouterr().err


def test_importers_sit_on_the_trace_layer():
    pkg = Path(cachesim.__file__).parent / "importers"
    used = set()
    for src in pkg.glob("*.py"):
        for node in ast.walk(ast.parse(src.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("cachesim"):
                used.add(node.module.split(".")[1])
    assert used <= {"trace", "errors", "importers"}, used


# -- the generic decision log (docs/import.md's template and worked example) -----------------

DOC = Path(__file__).resolve().parents[1] / "docs" / "import.md"


def _doc_blocks() -> tuple[str, str, str]:
    """The template mapping, the worked example's log and its mapping, as docs/import.md shows them."""
    text = DOC.read_text()
    part = text[text.index("## Format `decision-log`"):]
    template = re.search(r"### Template mapping\n\n```toml\n(.*?)```", part, re.S).group(1)
    log = re.search(r"`run.jsonl`.*?```json\n(.*?)```", part, re.S).group(1)
    mapping = re.search(r"`run.toml`:\n\n```toml\n(.*?)```", part, re.S).group(1)
    return template, log, mapping


def _example(tmp_path: Path, suffix: str = ".jsonl") -> tuple[Path, Path]:
    _, log, mapping = _doc_blocks()
    src = tmp_path / f"run{suffix}"
    frame = pl.read_ndjson(io.BytesIO(log.encode()))
    {".jsonl": lambda: src.write_text(log), ".csv": lambda: frame.write_csv(src),
     ".parquet": lambda: frame.write_parquet(src)}[suffix]()
    (tmp_path / "run.toml").write_text(mapping)
    return src, tmp_path / "run.toml"


def test_the_template_mapping_is_valid(tmp_path):
    template, _, _ = _doc_blocks()
    (tmp_path / "t.toml").write_text(template)
    m = load_mapping(tmp_path / "t.toml")
    assert m["columns"]["plan"] == "action" and m["metadata"] == {"held": "int", "door_open": "bool"}


@pytest.mark.parametrize("suffix", [".jsonl", ".csv", ".parquet"])
def test_worked_example_imports_as_the_docs_say(tmp_path, suffix):
    src, mapping = _example(tmp_path, suffix)
    assert _import(tmp_path, src, extra=("--map", str(mapping))) == 0
    path = tmp_path / "out" / "kitchen-kitchen-1.mcap"
    assert validate_file(str(path)) == []
    ep = read_episode(path)
    assert ep.decisions.sort(["step", "agent"])["plan_type"].to_list() == ["goto", "wait", "open", "grab"]
    assert ep.llm_calls["latency_s"].sort().to_list() == [1.25, 3.5, 4.5]
    assert (ep.info.end_step, ep.info.success, ep.info.step_budget) == (9, True, 20)
    assert ep.decisions.filter(ep.decisions["agent"] == "r1")["meta.door_open"].to_list() == [False, False, True]
    assert any("a plan ends where the agent's next begins" in a for a in ep.info.provenance["assumptions"])
    r = cachesim.replay(str(path), strategy="sync", delay="recorded", seed=0, jit=False)
    assert r.totals["latency_s"] == pytest.approx(9 * 0.5 + 9.25)


def test_a_bad_decision_log_row_names_line_and_column(tmp_path, capsys):
    src, mapping = _example(tmp_path)
    lines = src.read_text().splitlines()
    lines[2] = lines[2].replace('"step": 6', '"step": "six"')
    src.write_text("\n".join(lines) + "\n")
    assert _import(tmp_path, src, extra=("--map", str(mapping))) == 1
    assert f"refused: {src}: line 3: field 'step': expected a whole number; got 'six'" in capsys.readouterr().out


def test_a_mapping_naming_a_missing_column_is_refused(tmp_path, capsys):
    src, mapping = _example(tmp_path)
    mapping.write_text(mapping.read_text().replace('latency_s = "latency"', 'latency_s = "lat_ms"'))
    assert _import(tmp_path, src, extra=("--map", str(mapping))) == 2
    assert f"{src}: field 'lat_ms': no such column (named in {mapping}" in capsys.readouterr().err


# -- OpenTelemetry GenAI spans, produced by the real opentelemetry-sdk -----------------------

def _otlp_file(path: Path, *, episodes: int = 1, bad_tokens: bool = False) -> None:
    """Spans an instrumented agent would export: per episode (one OTel trace) two decisions of
    agent 'scout' with a chat span each, and one orphan chat span of agent 'helper'; times set
    explicitly (ns), encoded by the OTLP exporter's encoder, written one request per line with
    hex ids as the collector's file exporter does."""
    trace_sdk = pytest.importorskip("opentelemetry.sdk.trace", reason="needs the test extra: pip install -e '.[test]'")
    encoder = pytest.importorskip("opentelemetry.exporter.otlp.proto.common.trace_encoder")
    from google.protobuf.json_format import MessageToDict
    from opentelemetry.sdk.resources import Resource
    from opentelemetry.sdk.trace.export import SimpleSpanProcessor
    from opentelemetry.sdk.trace.export.in_memory_span_exporter import InMemorySpanExporter
    from opentelemetry.trace import set_span_in_context

    exporter = InMemorySpanExporter()
    provider = trace_sdk.TracerProvider(resource=Resource.create({"service.name": "helper"}))
    provider.add_span_processor(SimpleSpanProcessor(exporter))
    tracer = provider.get_tracer("my-agent")
    s = 1_000_000_000
    for e in range(episodes):
        t = 1_700_000_000 * s + e * 1000 * s
        root = tracer.start_span("episode", start_time=t, attributes={"episode.success": e == 0})
        ctx = set_span_in_context(root)
        for k, (plan, tin, tout, lat) in enumerate((("explore room 2", 3100, 820, 14.25), ("grasp apple", 2900, 400, 9.5))):
            dec = tracer.start_span("decision", context=ctx, start_time=t + k * 30 * s, attributes={
                "gen_ai.agent.name": "scout", "decision.plan": plan, "decision.step": k * 50, "held": k})
            chat = tracer.start_span("chat gpt-5", context=set_span_in_context(dec), start_time=t + k * 30 * s, attributes={
                "gen_ai.operation.name": "chat", "gen_ai.request.model": "gpt-5", "gen_ai.response.model": "gpt-5",
                "gen_ai.usage.input_tokens": "many" if bad_tokens and k == 1 else tin, "gen_ai.usage.output_tokens": tout})
            chat.end(end_time=t + k * 30 * s + int(lat * s))
            dec.end(end_time=t + k * 30 * s + int(lat * s))
        orphan = tracer.start_span("chat gpt-5", context=ctx, start_time=t + 70 * s, attributes={
            "gen_ai.request.model": "gpt-5", "gen_ai.usage.input_tokens": 500, "gen_ai.usage.output_tokens": 50})
        orphan.end(end_time=t + 72 * s)
        root.end(end_time=t + 80 * s)
    lines = []
    for span in exporter.get_finished_spans():
        doc = MessageToDict(encoder.encode_spans([span]))
        for rs in doc["resourceSpans"]:
            for ss in rs["scopeSpans"]:
                for sp in ss["spans"]:
                    for key in ("traceId", "spanId", "parentSpanId"):
                        if key in sp:
                            sp[key] = base64.b64decode(sp[key]).hex()
        lines.append(json.dumps(doc))
    path.write_text("\n".join(lines) + "\n")


def test_otel_genai_spans_import_with_their_latencies(tmp_path, capsys):
    src = tmp_path / "spans.jsonl"
    _otlp_file(src, episodes=2)
    mapping = tmp_path / "otel.toml"
    mapping.write_text('[metadata]\nheld = "int"\n\n[episode]\nbenchmark = "scouting"\nstep_budget = 200\n'
                       'seconds_per_step = 0.5\n')
    assert _import(tmp_path, src, extra=("--map", str(mapping))) == 0
    assert "OTLP JSON, 12 spans (6 GenAI calls), 2 episodes" in capsys.readouterr().out
    files = sorted((tmp_path / "out").glob("*.mcap"))
    assert len(files) == 2 and all(validate_file(str(f)) == [] for f in files)
    eps = [read_episode(f) for f in files]
    ep = next(e for e in eps if e.info.success)
    assert {a.id for a in ep.info.agents} == {"scout", "helper"}
    calls = ep.llm_calls.sort(["agent", "step"])
    assert calls["latency_s"].to_list() == [2.0, 14.25, 9.5]
    assert calls["decision"].to_list() == [None, 0, 1]
    assert calls.filter(calls["agent"] == "helper")["step"].to_list() == [140]  # 70 s at 0.5 s per step
    assert ep.decisions["plan_type"].to_list() == ["explore", "grasp"] and ep.decisions["meta.held"].to_list() == [0, 1]
    assert ep.info.wall_clock_us == 140 * 500_000 + 25_750_000
    assert any("call latency = the LLM span's end minus its start" in a for a in ep.info.provenance["assumptions"])


def test_a_bad_otel_attribute_names_line_and_attribute(tmp_path, capsys):
    src = tmp_path / "spans.jsonl"
    _otlp_file(src, bad_tokens=True)
    assert _import(tmp_path, src) == 1
    out = capsys.readouterr().out
    assert re.search(rf"refused: {re.escape(str(src))}: line \d+: field 'resourceSpans\[0\]\.scopeSpans\[0\]\."
                     r"spans\[0\]\.attributes\[gen_ai\.usage\.input_tokens\]': expected int; got 'many'", out)


@pytest.mark.parametrize("build", [coela_run, combo_run, coherent_run], ids=["coela", "combo", "coherent"])
def test_the_four_strategies_replay_imported_traces(tmp_path, build):
    build(tmp_path / "logs")
    assert _import(tmp_path, tmp_path / "logs") == 0
    for strategy in ("sync", "parallel", "speculative", "agenticcache"):
        r = cachesim.replay(str(tmp_path / "out"), strategy=strategy, delay="lognormal", seed=0, jit=False)
        assert r.totals["latency_s"] > 0, strategy
