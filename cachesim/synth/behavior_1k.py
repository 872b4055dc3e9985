"""BEHAVIOR-1K (COHERENT): a robot arm, a robot dog and a quadrotor relay objects across a house.

The task model follows the COHERENT framework the paper ran (``src/experiment/PEFA/``): an
oracle LLM gives one robot an instruction per environment step, and that robot's LLM turns it
into one action (COHERENT's ``ArenaMP.step``). The three robots reach different things: the arm
is fixed on a table (the *arm table*) and grabs and puts what is on it or in a landed drone's
basket; the dog walks the house, opens containers, and carries objects; the quadrotor flies its
basket between tables and lands on them. An episode asks for ``n_objects`` goal objects (the
*goal subjects*) to be put into or onto their destinations (the *goal objects*), one after the
other, each along one of three relays, as in the four episodes the artifact counts (env0/15,
env1/10, env2/11, env3/16):

- ``arm-to-dog`` via a closed container (probability ``p_route[0]``): the subject lies on the arm
  table, the destination is a fridge-like container in the dog's part of the house. The drone
  flies to the arm table and lands; the arm grabs the subject and puts it into the basket; the
  drone flies to a table near the dog and lands; the dog, after opening the container, walks to
  the basket, grabs the subject, walks to the container and puts it in.
- ``arm-to-dog`` to an open destination (``p_route[1]``): the same without opening.
- ``dog-to-arm`` (``p_route[2]``): the subject is in the dog's part, the destination on the arm
  table; the drone flies to the dog, the dog fetches the subject into the basket, the drone
  flies to the arm table and the arm puts the subject in place.

Each robot's next useful action follows from the state (where the subject is, what each robot
holds, where the drone is and whether it is landed, whether the container is open). The oracle
picks the robot that can advance the current relay and lets it act until it has to wait for
another robot (the artifact's logs show such bursts); the dog's preparation (walking to the
container and opening it) is interleaved earlier with probability ``p_prep_early`` per turn and
may be split (``p_prep_split``). The other robots wait meanwhile: a wait is one decision lasting
until the burst ends, so a robot's trace reads as COHERENT's logs do (actions, a gap, actions).
A robot with no part left in the episode stops (next_plan returns None).

The loop is COHERENT's synchronous baseline (``MECHANICS.md`` 3.1-3.2): one step is one oracle
turn, and it costs two LLM calls in series, the oracle's (which picks one robot and instructs
it; purpose ``oracle``, recorded on that robot's channel) and the addressed robot's; then that
robot's action runs, instantly. Robots the oracle did not address make no call: their waits are
decisions with no call. Actions never fail in the environment (the menu holds only valid
actions), so what a weak planner wastes is turns: a wasted turn (probability ``waste_rate`` per
oracle turn, :data:`PLANNER_WASTE` per model; a run of wasted turns is geometric) addresses a
robot that has nothing useful to do, which answers wait (an unproductive wait decision with both
calls), or, with probability ``waste_rate x wrong_action_share``, does a valid but useless action
that the artifact lists as offered but not chosen by GPT-5 (``movetowards_door``, ``close``,
``grab`` of another object, ...; a wrong walk, flight or landing takes the robot elsewhere, and
closing the opened destination undoes the opening, so the robot has more to do). Inside a
robot's run of actions a useless action comes with probability ``waste_rate x
in_burst_share``. As in COHERENT, the budget counts oracle responses: an episode fails when it
runs past twice its ground-truth step count (the number of actions of its relays done without
waste); that is the episode's ``step_budget``, and a failing episode runs into it.

Plan types are the artifact's names (``movetowards_drone_basket``, ``grab_goal_subj``,
``takeoff_from_instruction``, ...; ``generate_pefa_cache_data.py`` derives them from the target
of each COHERENT action). A flight to the table near the dog is ``movetowards_instruction`` when
the oracle's instruction names the table (probability ``p_named_flight``) and ``movetowards``
otherwise, as the artifact's quadrotor shows. Plan text is ``<type> <object>(id)``, with ids of
a per-episode scene.

One step is one oracle turn (one robot acts); the budget is twice the episode's ground truth (the
profile's ``step_budget``, 30, only bounds it; ground truths are 12-14). Metadata (per robot, at the decision): the
artifact's binary context features ``has_colocated_agent`` (arm: a drone is landed on its
table; dog: another robot is in its room; quadrotor: it is landed where another robot is),
``has_grabbed``, ``basket_has_items``, ``goal_object_on_same_surface`` (an undelivered goal
subject or destination is on the arm's table, by the drone's landing spot, or next to the dog),
and ``objects_delivered``, ``basket_items``, ``quadrotor_landed``, ``container_open``.
Sub-goals: the objects delivered.

The published context code ``s`` (goal object on the arm's surface) is 0 at every arm step,
even when the arm grabs the subject from its own table; our field follows its definition, so it
is 1 there. ``seconds_per_step`` (1 s per oracle turn) is an assumption: the graph update is
instant, but each of the turn's two calls is awaited by a loop that polls every second, which
adds half a second to each on average.

Calibration: against the three robots' tables (4 GPT-5 episodes, 69 transitions), each robot's
decisions counted as COHERENT counts its log (:data:`CALIBRATION_SPEC`); the distance reached
(:data:`CALIBRATION`) is well below what sampling noise alone gives for so small a sample.
Wasted turns addressed to idle robots are gaps in COHERENT's counting, so they leave it alone;
the useless actions do not (the first version, whose every wasted turn was one, at waste 0.05,
reached 0.086; the fitted gpt-5 waste, 0.55, with ``wrong_action_share`` 0.2 and
``in_burst_share`` 0.1, reaches 0.111).

Sync baseline (``table2_sync.csv``; :mod:`cachesim.synth.calibration`): :data:`PLANNER_WASTE` is
fitted on the measured success rates (0.972 / 0.944 / 0.25) and, for gpt-5 and gpt-5-mini,
on their wall clocks: the measured 336 s and 181 s per episode need 18-28 and 13-20 oracle
turns at 2 calls of 7.1 s and 5.2 s (the paper's range), so the two run about 19 turns (ground
truth: about 13), with the same waste rate (the table's wall clock has gpt-5-mini faster than
gpt-5, which only the latency presets can say). **Not reachable:** gpt-5-nano's 1046 s per
episode. Its episodes stop at twice the ground truth (about 26 turns, 52 calls), so at most
52 x 7.1 s = 370 s; reaching 1046 s within 1.25x (837 s) needs 59 turns, i.e. a ground truth of
29 or more, while gpt-5-mini's 181 s allows at most 20 turns at the range's lowest latency, so at
most that ground truth. The three measured cells are inconsistent with this loop and the
paper's per-call latency range; the generated gpt-5-nano cell is at about 0.37x.

Not modelled: the robots' offered action lists (``available`` is None), and the oracle's
instruction text (an oracle call's ``plan`` is the action it led to).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from cachesim.errors import ConfigError
from cachesim.synth._calibrate import CalibrationSpec, CountingRule
from cachesim.synth._joint import JointDecisionModel
from cachesim.synth.base import PROFILES, BenchmarkProfile, EnvEventSpec, PlanChoice
from cachesim.trace.episode import FieldSpec

ARM, DOG, QUAD = "robot_arm", "robot_dog", "quadrotor"
AGENTS: tuple[tuple[str, str], ...] = ((ARM, ARM), (DOG, DOG), (QUAD, QUAD))

WAIT = "wait"
ROUTES: tuple[str, ...] = ("arm_to_dog_closed", "arm_to_dog_open", "dog_to_arm")

DISTRACTORS: dict[str, tuple[str, ...]] = {
    ARM: ("open", "puton", "grab", "putinto", "put_basket"),
    DOG: ("movetowards_door", "movetowards", "close", "puton"),
    QUAD: ("movetowards", "land_on"),
}
"""Per robot, the plan types the artifact lists as offered but not chosen by GPT-5: what a
wasted decision looks like."""

PLAN_TYPES: tuple[str, ...] = (
    "takeoff_from_instruction", "movetowards_agent_surface", "land_on_agent_surface",
    "movetowards_instruction", "movetowards", "land_on_instruction", "land_on",
    "grab_goal_subj", "put_drone_basket", "put_goal_obj", "open", "puton", "grab", "putinto", "put_basket",
    "movetowards_goal_obj_open", "movetowards_goal_subj", "movetowards_drone_basket", "movetowards_goal_obj",
    "movetowards_door", "close", WAIT,
)
"""The union of the three robots' plan types in the artifact files."""

METADATA_FIELDS: tuple[FieldSpec, ...] = (
    FieldSpec("has_colocated_agent", "bool", 1, "another robot shares this robot's surface or room"),
    FieldSpec("has_grabbed", "bool", 1, "this robot holds an object"),
    FieldSpec("basket_has_items", "bool", 1, "the drone's basket is not empty"),
    FieldSpec("goal_object_on_same_surface", "bool", 1, "an undelivered goal subject or destination is within reach"),
    FieldSpec("objects_delivered", "int", 2, "goal subjects in place"),
    FieldSpec("basket_items", "int", 2, "objects in the drone's basket"),
    FieldSpec("quadrotor_landed", "bool", 1, "the drone is landed"),
    FieldSpec("container_open", "bool", 1, "the current destination is open (or needs no opening)"),
)

CALIBRATION_SPEC = CalibrationSpec(
    files={
        ARM: "behavior-1k/cache_data_robot_arm.json",
        DOG: "behavior-1k/cache_data_robot_dog.json",
        QUAD: "behavior-1k/cache_data_quadrotor.json",
    },
    rule=CountingRule(start_key="None", wait_gaps=True, from_key_pattern="_instruction"),
)
"""COHERENT counts each robot's log: a gap is one ``wait``, the log ends with ``-> wait``, and
``_instruction`` is stripped from from-keys."""

CALIBRATION = (
    "count-weighted total variation 0.111 against the 69 transitions of the three robots' "
    "behavior-1k/cache_data_*.json, pooled (robot arm 0.084, robot dog 0.134, quadrotor 0.104; 300 gpt-5 "
    "episodes, seed 0). Sampling noise alone: a sample of the published size drawn from the model is 0.196 "
    "from the model on average (95th percentile 0.240); a bootstrap resample of the published counts is "
    "0.068 from them"
)
"""The distance :func:`cachesim.synth._calibrate.measure` reaches; ``tests/test_synth_profiles.py`` pins it."""

ARM_TABLES = ("kitchen table", "bar counter", "high kitchen table", "display table")
DOG_TABLES = ("dining table", "coffee table", "garage table", "pedestal table")
PADS = ("side table", "sofa table", "tv stand")
SUBJECTS = ("bread", "milkbox", "cup", "plate", "apple", "banana", "cookbook", "chocolate bar",
            "paper sheet", "mail", "rag", "hot dog", "wallet", "coffee cup")
CLOSED_DESTS = ("fridge", "microwave", "cabinet")
OPEN_DESTS = ("storage shelf", "box", "bucket", "chair", "coffee table")
ARM_DESTS = ("plate", "tray", "shopping basket", "plastic bag")
CLUTTER = ("sofa", "lamp", "trash can", "towel", "book", "vase")
CLUTTER_SURFACES = ("bookshelf", "bed", "counter top", "desk")


PLANNER_WASTE: dict[str, float] = {"gpt-5": 0.55, "gpt-5-mini": 0.55, "gpt-5-nano": 0.80}
"""Per planner model, the probability that an oracle turn is wasted (module docstring): fitted on
the measured sync success rates and wall clocks."""

@dataclass(frozen=True)
class BehaviorConfig:
    """Knobs of the BEHAVIOR-1K task model (defaults: the calibrated values). ``p_route`` weighs
    the three relays of :data:`ROUTES`; with more objects, raise ``step_budget`` too (the
    episode limit is the smaller of it and twice the ground truth, about 13 steps per object)."""

    step_budget: int = 30
    seconds_per_step: float = 1.0
    wrong_action_share: float = 0.2
    """A wasted oracle turn is a wrong (valid, useless) action with probability ``waste_rate x
    wrong_action_share``, else the addressed robot answers wait: weaker planners act wrongly
    more often, stronger ones mostly idle."""
    in_burst_share: float = 0.1
    """Factor on ``waste_rate`` for a wrong action inside a robot's run of actions."""
    n_objects: int = 1
    p_route: tuple[float, float, float] = (0.5, 0.25, 0.25)
    p_prep_early: float = 0.25
    p_prep_split: float = 0.9
    p_named_flight: float = 0.75
    p_dog_in_arm_room: float = 0.75


@dataclass
class _Obj:
    name: str
    route: str
    where: str
    dest: str


@dataclass
class _World:
    """The copyable task state: planned on a copy, applied to the real one at plan ends."""

    objs: list[_Obj]
    arm_holds: int | None = None
    dog_holds: int | None = None
    dog_at: str = "start"
    quad_landed: str | None = "pad"
    quad_over: str | None = "pad"
    basket: list[int] = field(default_factory=list)
    opened: set[int] = field(default_factory=set)

    def copy(self) -> _World:
        return replace(self, objs=[replace(o) for o in self.objs], basket=list(self.basket), opened=set(self.opened))

    def current(self) -> int | None:
        return next((i for i, o in enumerate(self.objs) if o.where != "delivered"), None)

    @property
    def delivered(self) -> int:
        return sum(o.where == "delivered" for o in self.objs)


@dataclass(frozen=True)
class _Act:
    robot: str
    plan_type: str
    target: str
    effect: tuple[str, ...] = ()
    wasted: bool = False


class Behavior1kEpisode(JointDecisionModel):
    """The task state of one BEHAVIOR-1K episode and the oracle's schedule of turns."""

    def __init__(self, cfg: BehaviorConfig, rng: np.random.Generator, waste_rate: float) -> None:
        super().__init__([a for a, _ in AGENTS], rng, waste_rate)
        self.cfg = cfg
        ids = iter(int(x) for x in rng.permutation(np.arange(2, 90)))

        def named(pool: tuple[str, ...]) -> str:
            return f"<{pool[int(rng.integers(len(pool)))]}>({next(ids)})"

        self.names = {"arm": named(ARM_TABLES), "dog": named(DOG_TABLES), "pad": named(PADS),
                      "basket": f"<basket>({next(ids)})", "door": f"<door>({next(ids)})",
                      "elsewhere": named(CLUTTER_SURFACES)}
        self.clutter = [f"<{c}>({next(ids)})" for c in CLUTTER]
        p = np.array(cfg.p_route, dtype=float)
        subjects = [SUBJECTS[int(k)] for k in rng.choice(len(SUBJECTS), cfg.n_objects, replace=False)]
        objs = []
        for s in subjects:
            route = ROUTES[int(rng.choice(len(ROUTES), p=p / p.sum()))]
            pool = {"arm_to_dog_closed": CLOSED_DESTS, "arm_to_dog_open": OPEN_DESTS}.get(route, ARM_DESTS)
            start = "dog_area" if route == "dog_to_arm" else "arm_table"
            objs.append(_Obj(f"<{s}>({next(ids)})", route, start, named(pool)))
        self.world = _World(objs)
        self.dog_shares_arm_room = bool(rng.random() < cfg.p_dog_in_arm_room)
        self.gt_steps = self._ground_truth_steps()
        self.limit = min(cfg.step_budget, 2 * self.gt_steps)
        self.step_budget = self.limit
        """The episode's budget: COHERENT fails a task past twice its ground-truth oracle responses."""
        self.burst: list[_Act] = []
        self.burst_start = 0
        self.acts: dict[str, _Act] = {}

    # -- robots' next useful actions ---------------------------------------------------------

    def policy(self, robot: str, w: _World, rng: np.random.Generator | None, prep_only: bool = False) -> _Act | None:
        """The action ``robot`` would take next in ``w`` to advance the current object, or None
        when it must wait for another robot (``prep_only``: only the dog's preparation)."""
        i = w.current()
        if i is None:
            return None
        o = w.objs[i]
        if robot == DOG:
            prep = o.route == "arm_to_dog_closed" and i not in w.opened and w.dog_holds is None
            if prep and (prep_only or (o.where == "basket" and w.quad_landed == "dog")):
                if w.dog_at != "dest":
                    return _Act(DOG, "movetowards_goal_obj_open", o.dest, ("dog_at", "dest"))
                return _Act(DOG, "open", o.dest, ("open", str(i)))
            if prep_only:
                return None
            if o.route == "dog_to_arm":
                if w.dog_holds == i and w.quad_landed == "dog":
                    if w.dog_at != "basket":
                        return _Act(DOG, "movetowards_drone_basket", self.names["basket"], ("dog_at", "basket"))
                    return _Act(DOG, "put_drone_basket", f"{o.name} {self.names['basket']}", ("dog_to_basket", str(i)))
                if o.where == "dog_area" and w.quad_landed == "dog":
                    if w.dog_at != "subject":
                        return _Act(DOG, "movetowards_goal_subj", o.name, ("dog_at", "subject"))
                    return _Act(DOG, "grab_goal_subj", o.name, ("dog_grab", str(i)))
                return None
            if w.dog_holds == i:
                if w.dog_at != "dest":
                    return _Act(DOG, "movetowards_goal_obj", o.dest, ("dog_at", "dest"))
                return _Act(DOG, "put_goal_obj", f"{o.name} {o.dest}", ("dog_deliver", str(i)))
            if o.where == "basket" and w.quad_landed == "dog":
                if w.dog_at != "basket":
                    return _Act(DOG, "movetowards_drone_basket", self.names["basket"], ("dog_at", "basket"))
                return _Act(DOG, "grab_goal_subj", o.name, ("dog_grab", str(i)))
            return None
        if robot == ARM:
            if o.route == "dog_to_arm":
                if w.arm_holds == i:
                    return _Act(ARM, "put_goal_obj", f"{o.name} {o.dest}", ("arm_deliver", str(i)))
                if o.where == "basket" and w.quad_landed == "arm":
                    return _Act(ARM, "grab_goal_subj", o.name, ("arm_grab", str(i)))
                return None
            if w.quad_landed != "arm":
                return None
            if w.arm_holds == i:
                return _Act(ARM, "put_drone_basket", f"{o.name} {self.names['basket']}", ("arm_to_basket", str(i)))
            if o.where == "arm_table":
                return _Act(ARM, "grab_goal_subj", o.name, ("arm_grab", str(i)))
            return None
        target = self._flight_target(o)
        if target is None or w.quad_landed == target:
            return None
        if w.quad_landed is not None:
            return _Act(QUAD, "takeoff_from_instruction", self.names[w.quad_landed], ("takeoff",))
        if w.quad_over != target:
            if target == "arm":
                return _Act(QUAD, "movetowards_agent_surface", self.names["arm"], ("fly", target))
            named = rng is None or rng.random() < self.cfg.p_named_flight
            return _Act(QUAD, "movetowards_instruction" if named else "movetowards", self.names[target], ("fly", target))
        land = "land_on_agent_surface" if target == "arm" else "land_on_instruction"
        return _Act(QUAD, land, self.names[target], ("land", target))

    @staticmethod
    def _flight_target(o: _Obj) -> str | None:
        if o.route == "dog_to_arm":
            return {"dog_area": "dog", "dog": "dog", "basket": "arm"}.get(o.where)
        return {"arm_table": "arm", "arm": "arm", "basket": "dog"}.get(o.where)

    def has_part(self, robot: str, w: _World) -> bool:
        """Whether ``robot`` still has something to do for an undelivered object."""
        parts = {
            ("dog_to_arm", "dog_area"): {DOG, QUAD, ARM}, ("dog_to_arm", "dog"): {DOG, QUAD, ARM},
            ("dog_to_arm", "basket"): {QUAD, ARM}, ("dog_to_arm", "arm"): {ARM},
        }
        for o in w.objs:
            if o.where == "delivered":
                continue
            if o.route == "dog_to_arm":
                need = parts[(o.route, o.where)]
            else:
                need = {"arm_table": {ARM, QUAD, DOG}, "arm": {ARM, QUAD, DOG}, "basket": {QUAD, DOG}, "dog": {DOG}}[o.where]
            if robot in need:
                return True
        return False

    # -- the oracle's turns ------------------------------------------------------------------

    def plan_burst(self, w: _World, rng: np.random.Generator | None) -> list[_Act]:
        """The actions of the next oracle turn, one robot acting until it must wait; planned on
        (and advancing) ``w``. Without ``rng``: the waste-free ground-truth choice."""
        useful = {r: self.policy(r, w, None) for r in (QUAD, ARM, DOG)}
        critical = [r for r, a in useful.items() if a is not None]
        prep = self.policy(DOG, w, None, prep_only=True) is not None and useful[DOG] is None
        if rng is not None and rng.random() < self.waste_rate:
            active = [r for r in (ARM, DOG, QUAD) if self.has_part(r, w)] or [ARM, DOG, QUAD]
            idle = [r for r in active if useful[r] is None] or active
            robot = idle[int(rng.integers(len(idle)))]
            if rng.random() >= self.waste_rate * self.cfg.wrong_action_share:
                return [_Act(robot, WAIT, "", wasted=True)]
            wasted = self.distractor(robot, w, rng)
            self.effect(w, wasted.effect)
            return [wasted]
        if prep and (not critical or (rng is not None and rng.random() < self.cfg.p_prep_early)):
            robot, prep_only = DOG, True
        elif critical:
            robot, prep_only = critical[0], False
        else:
            return []
        acts: list[_Act] = []
        while len(acts) < 32:
            a = self.policy(robot, w, rng, prep_only=prep_only)
            if a is None:
                break
            if rng is not None and rng.random() < self.waste_rate * self.cfg.in_burst_share:
                wasted = self.distractor(robot, w, rng)
                acts.append(wasted)
                self.effect(w, wasted.effect)
                a = self.policy(robot, w, rng, prep_only=prep_only)
                if a is None:
                    break
            acts.append(a)
            self.effect(w, a.effect)
            if prep_only and rng is not None and rng.random() < self.cfg.p_prep_split:
                break
        return acts

    def _any_active(self) -> str:
        return next((r for r in (ARM, DOG, QUAD) if self.has_part(r, self.world)), ARM)

    def distractor(self, robot: str, w: _World, rng: np.random.Generator) -> _Act:
        """A wasted decision of ``robot`` in ``w``: no progress; a wrong walk, flight or
        landing takes the robot elsewhere and closing the open destination undoes the opening,
        so the robot has more to do afterwards."""
        kinds = DISTRACTORS[robot]
        kind = kinds[int(rng.integers(len(kinds)))]
        thing = self.clutter[int(rng.integers(len(self.clutter)))]
        effect: tuple[str, ...] = ()
        if kind == "movetowards_door":
            thing, effect = self.names["door"], ("dog_at", "elsewhere")
        elif robot == DOG and kind == "movetowards":
            effect = ("dog_at", "elsewhere")
        elif kind == "close" and (i := w.current()) is not None and i in w.opened:
            thing, effect = w.objs[i].dest, ("close", str(i))
        elif robot == QUAD and w.quad_landed is None:
            effect = ("fly", "elsewhere") if kind == "movetowards" else ("land", "elsewhere")
            thing = self.names["elsewhere"]
        return _Act(robot, kind, thing, effect, wasted=True)

    def _ground_truth_steps(self) -> int:
        w = self.world.copy()
        n = 0
        while w.current() is not None and n < 200:
            acts = self.plan_burst(w, None)
            if not acts:
                break
            n += len(acts)
        return n

    # -- effects -----------------------------------------------------------------------------

    def effect(self, w: _World, eff: tuple[str, ...]) -> list[tuple[str, str]]:
        """Apply one action's effect to ``w``; return (event kind, detail) pairs."""
        if not eff:
            return []
        kind, arg = eff[0], eff[1] if len(eff) > 1 else ""
        if kind == "takeoff":
            w.quad_landed = None
            return []
        if kind == "fly":
            w.quad_over = arg
            return []
        if kind == "land":
            w.quad_landed = arg
            return [("quadrotor_landed", self.names[arg])] if arg != "elsewhere" else []
        if kind == "dog_at":
            w.dog_at = arg
            return []
        i = int(arg)
        o = w.objs[i]
        if kind == "open":
            w.opened.add(i)
            return [("container_opened", o.dest)]
        if kind == "close":
            w.opened.discard(i)
            return [("container_closed", o.dest)]
        if kind == "arm_grab" or kind == "dog_grab":
            if o.where == "basket":
                w.basket.remove(i)
            o.where = "arm" if kind == "arm_grab" else "dog"
            if kind == "arm_grab":
                w.arm_holds = i
            else:
                w.dog_holds = i
            return []
        if kind in ("arm_to_basket", "dog_to_basket"):
            o.where = "basket"
            w.basket.append(i)
            if kind == "arm_to_basket":
                w.arm_holds = None
            else:
                w.dog_holds = None
            return [("object_in_basket", o.name)]
        o.where = "delivered"
        if kind == "arm_deliver":
            w.arm_holds = None
        else:
            w.dog_holds = None
        return [("object_delivered", f"{o.name} {o.dest}")]

    # -- JointDecisionModel hooks -----------------------------------------------------------

    def continue_to(self, step: int) -> None:
        """Plan on past the budget to ``step`` (the generator's continuation of a failed task)."""
        self.limit = max(self.limit, int(step))

    @property
    def task_complete(self) -> bool:
        return self.world.current() is None

    @property
    def subgoals_done(self) -> int:
        return self.world.delivered

    def decide(self, step: int, agents: tuple[str, ...]) -> Mapping[str, PlanChoice | None]:
        if step >= self.limit or self.task_complete:
            return dict.fromkeys(agents)
        if step >= self.burst_start + len(self.burst):
            plan = self.world.copy()
            self.burst = self.plan_burst(plan, self.rng) or [self.distractor(self._any_active(), plan, self.rng)]
            self.burst_start = step
        end = min(self.burst_start + len(self.burst), self.limit)
        acting = self.burst[0].robot
        out: dict[str, PlanChoice | None] = {}
        for agent in agents:
            meta = self.metadata(agent)
            if agent == acting and step - self.burst_start < len(self.burst):
                a = self.burst[step - self.burst_start]
                self.acts[agent] = a
                delivers = a.effect[:1] in (("dog_deliver",), ("arm_deliver",))
                out[agent] = PlanChoice(
                    plan=f"{a.plan_type} {a.target}".strip(), plan_type=a.plan_type, duration=1, metadata=meta,
                    subgoals_completed=int(delivers), productive=not a.wasted, calls=("oracle", "plan"),
                )
            elif self.has_part(agent, self.world) and end > step:
                self.acts.pop(agent, None)
                out[agent] = PlanChoice(plan=WAIT, plan_type=WAIT, duration=end - step, metadata=meta,
                                        productive=False, calls=())
            else:
                out[agent] = None
        return out

    def apply(self, agent: str, choice: PlanChoice, end_step: int) -> list[EnvEventSpec]:
        a = self.acts.pop(agent, None)
        if a is None:
            return []
        return [EnvEventSpec(end_step, kind, detail=detail) for kind, detail in self.effect(self.world, a.effect)]

    def metadata(self, robot: str) -> dict[str, int | bool]:
        w = self.world
        i = w.current()
        o = w.objs[i] if i is not None else None
        if robot == ARM:
            coloc = w.quad_landed == "arm"
            near = o is not None and (o.where == "arm_table" or (o.route == "dog_to_arm" and o.where != "dog_area"))
            grabbed = w.arm_holds is not None
        elif robot == DOG:
            coloc = w.quad_over in ("dog", "pad") or self.dog_shares_arm_room
            near = o is not None and ((w.dog_at == "dest" and o.route != "dog_to_arm")
                                      or (w.dog_at == "subject" and o.where == "dog_area")
                                      or (w.dog_at == "basket" and o.where == "basket"))
            grabbed = w.dog_holds is not None
        else:
            coloc = w.quad_landed == "arm" or (w.quad_landed in ("dog", "pad") and w.dog_at != "start")
            near = o is not None and o.where == "basket"
            grabbed = False
        return {
            "has_colocated_agent": bool(coloc),
            "has_grabbed": grabbed,
            "basket_has_items": bool(w.basket),
            "goal_object_on_same_surface": bool(near),
            "objects_delivered": w.delivered,
            "basket_items": len(w.basket),
            "quadrotor_landed": w.quad_landed is not None,
            "container_open": o is None or o.route != "arm_to_dog_closed" or i in w.opened,
        }


def behavior_1k_profile(cfg: BehaviorConfig | None = None) -> BenchmarkProfile:
    """The BEHAVIOR-1K profile with the given task-model knobs (default: the calibrated ones)."""
    cfg = cfg or BehaviorConfig()
    if not 1 <= cfg.n_objects <= len(SUBJECTS):
        raise ConfigError(f"n_objects must be 1..{len(SUBJECTS)}; got {cfg.n_objects!r}")
    if len(cfg.p_route) != len(ROUTES) or min(cfg.p_route) < 0 or sum(cfg.p_route) <= 0:
        raise ConfigError(f"p_route must be {len(ROUTES)} non-negative weights, not all 0; got {cfg.p_route!r}")

    def new_episode(rng: np.random.Generator, waste_rate: float) -> Behavior1kEpisode:
        return Behavior1kEpisode(cfg, rng, waste_rate)

    return BenchmarkProfile(
        name="behavior-1k",
        agents=AGENTS,
        step_budget=cfg.step_budget,
        seconds_per_step=cfg.seconds_per_step,
        plan_types=PLAN_TYPES,
        metadata_fields=METADATA_FIELDS,
        subgoals_total=cfg.n_objects,
        latency_family="behavior",
        new_episode=new_episode,
        success_rule="all",
        published_bigrams=tuple(CALIBRATION_SPEC.files.values()),
        calibration=CALIBRATION,
        prompt_family="coherent",
        planner_waste=PLANNER_WASTE,
    )


PROFILE: BenchmarkProfile = behavior_1k_profile()
"""The calibrated profile."""


@PROFILES.register("behavior-1k")
def behavior_1k() -> BenchmarkProfile:
    return PROFILE
