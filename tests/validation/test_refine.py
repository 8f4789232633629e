"""The refinement's coordinate search and the guard of a converged search, as pure functions on a fake simulator.

The fake building: each zone's energy depends on its own constant (a bowl with its minimum at a zone-specific
fraction) plus a shared-loop term that couples the zones; discomfort rises when a zone goes below a comfort
threshold. The search must find each zone's best constant above the floor, keep the comfort limit, keep to its
budget and say whether it converged.
"""

from __future__ import annotations

import itertools
import json
import math

import pytest

from bsel.selection import Assignment
from bsel.selection.assignment import fixed_fraction, fixed_id
from bsel.validation.guard import guard_of_converged_search, hand_back_search
from bsel.validation.refine import RefineResult, auto_group_size, coordinate_search, move_groups, zone_candidates

ZONES = ["a", "b", "c"]
FLOORS = {"a": 0.15, "b": 0.25, "c": None}  # c: a scheduled minimum (0.3 in the fake default)
DEFAULT = {"a": 0.15, "b": 0.25, "c": 0.3}
BEST = {"a": 0.2, "b": 0.4, "c": 0.1}  # each zone's own optimum
COMFORT_BELOW = {"a": 0.0, "b": 0.0, "c": 0.15}  # c is uncomfortable below 0.15


def fraction_of(zone: str, pid: str | None) -> float:
    f = fixed_fraction(pid)
    if pid is None:
        return DEFAULT[zone]
    if f is None:  # a library policy: acts like 0.5
        f = 0.5
    floor = FLOORS[zone] if FLOORS[zone] is not None else 0.0
    return max(f, floor)


def fake_kpis(assignment: dict[str, str | None]) -> dict[str, float]:
    fr = {z: fraction_of(z, assignment.get(z)) for z in ZONES}
    energy = sum(100 * (fr[z] - BEST[z]) ** 2 for z in ZONES) + 10 * sum(fr.values())  # shared loop
    discomfort = 1.0 + sum(5.0 for z in ZONES if fr[z] < COMFORT_BELOW[z])
    total = 50.0 + energy
    carriers = {"gas_kwh": 0.0, "district_heating_kwh": 0.0, "district_cooling_kwh": 0.0, "other_fuels_kwh": 0.0}
    kpis = {"total_kwh": total, "hvac_electricity_kwh": total, **carriers, "discomfort_kh": discomfort}
    return {**kpis, "discomfort_total_kh": discomfort * len(ZONES)}


class FakeSimulator:
    def __init__(self):
        self.calls = 0
        self.batches: list[int] = []

    def __call__(self, batch):
        self.calls += len(batch)
        self.batches.append(len(batch))
        return {label: fake_kpis(a.assignment()) for label, a in batch.items()}


def test_candidates_stay_above_each_zones_floor():
    cands = zone_candidates(ZONES, FLOORS, fractions=(0.1, 0.2, 0.3, 0.4), policies={"a": ["p1", "p2"]})
    assert cands["a"] == [None, fixed_id(0.2), fixed_id(0.3), fixed_id(0.4), "p1", "p2"]
    assert cands["b"] == [None, fixed_id(0.3), fixed_id(0.4)]  # 0.1 and 0.2 lie below the floor 0.25
    assert cands["c"] == [None] + [fixed_id(f) for f in (0.1, 0.2, 0.3, 0.4)]  # scheduled: the runner floors


def _search(sim, **kw):
    fractions = (0.1, 0.2, 0.3, 0.4, 0.5)
    cands = zone_candidates(ZONES, FLOORS, fractions=fractions, policies=kw.pop("policies", None))
    starts = {"default": Assignment({z: None for z in ZONES})}
    starts.update({f"uniform {f}": Assignment({z: fixed_id(f) for z in ZONES}) for f in fractions})
    default = fake_kpis({})
    return coordinate_search(ZONES, cands, starts, sim, default, known={"default": default}, **kw), default


def test_search_finds_each_zones_best_constant_within_comfort():
    sim = FakeSimulator()
    result, default = _search(sim, max_runs=200, max_sweeps=5)
    assert isinstance(result, RefineResult) and result.converged
    # the fake is separable, so the coordinate search must reach the best of all combinations (brute force);
    # c's own optimum 0.1 is uncomfortable, so it must not be taken
    cands = zone_candidates(ZONES, FLOORS, fractions=(0.1, 0.2, 0.3, 0.4, 0.5))
    limit = default["discomfort_kh"] * 1.05
    combos = [dict(zip(ZONES, c, strict=True)) for c in itertools.product(*(cands[z] for z in ZONES))]
    best = min((c for c in combos if fake_kpis(c)["discomfort_kh"] <= limit), key=lambda c: fake_kpis(c)["total_kwh"])
    assert result.kpis["total_kwh"] == pytest.approx(fake_kpis(best)["total_kwh"])
    assert fraction_of("c", result.assignment["c"]) >= COMFORT_BELOW["c"]
    assert result.kpis["discomfort_kh"] <= result.discomfort_limit_kh == pytest.approx(default["discomfort_kh"] * 1.05)
    assert result.kpis["objective_energy"] < default["total_kwh"]
    assert result.runs == sim.calls and result.runs <= 200
    # every accepted move lowered the energy and kept comfort
    for start in {m["start"] for m in result.moves}:  # within each descent
        energies = [m["objective_energy"] for m in result.moves if m["start"] == start]
        assert energies == sorted(energies, reverse=True)
    descended = [k for k, v in result.starts.items() if "descent_energy" in v]
    assert len(descended) == 2 and result.start in descended  # two descents, the best end point wins
    assert result.kpis["objective_energy"] == min(result.starts[k]["descent_energy"] for k in descended)
    assert all(m["discomfort_kh"] <= result.discomfort_limit_kh for m in result.moves)
    # a zone's candidates go out as one parallel batch (its other candidates), never one run at a time
    assert max(sim.batches[1:]) > 1


def test_search_starts_from_the_best_comfortable_start():
    sim = FakeSimulator()
    result, _ = _search(sim, max_runs=200)
    start_energy = {k: v["objective_energy"] for k, v in result.starts.items() if v["feasible"]}
    assert result.start == min(start_energy, key=start_energy.get)
    assert not result.starts["uniform 0.1"]["feasible"]  # c below its comfort threshold


def test_search_keeps_to_its_budget_and_says_so():
    sim = FakeSimulator()
    result, _ = _search(sim, max_runs=10)
    assert result.runs <= 10 and sim.calls == result.runs and not result.converged


def test_library_policies_compete_with_constants():
    sim = FakeSimulator()
    result, _ = _search(sim, max_runs=300, policies={"b": ["policy-acting-0.5"]}, max_sweeps=5)
    assert result.converged
    assert result.assignment["b"] != "policy-acting-0.5"  # it acts like 0.5, worse for b than 0.3 or 0.4
    BEST["a"] = 0.55  # with the shared loop's 10 kWh per unit of fraction, a's best is now 0.5
    try:
        sim3 = FakeSimulator()
        better, _ = _search(sim3, max_runs=300, policies={"a": ["policy-acting-0.5"]}, max_sweeps=5)
    finally:
        BEST["a"] = 0.2
    assert better.assignment["a"] in ("policy-acting-0.5", fixed_id(0.5))  # where 0.5 is best, it is found


def test_guard_of_a_converged_search_keeps_it_or_hands_everything_back():
    sim = FakeSimulator()
    result, default = _search(sim, max_runs=200, max_sweeps=5)
    kept = guard_of_converged_search(result, {**default})
    assert kept.choice == "refined" and kept.runs == 0 and kept.assignment == result.assignment
    assert kept.verdict["improvement"]
    worse = RefineResult(
        assignment=dict(result.assignment),
        kpis={**result.kpis, "total_kwh": default["total_kwh"] + 1, "hvac_electricity_kwh": default["total_kwh"] + 1},
        start="default",
        converged=True,
    )
    back = guard_of_converged_search(worse, {**default})
    assert back.choice == "default" and all(p is None for p in back.assignment.values())
    assert set(back.reverted) == {z for z, p in result.assignment.items() if p is not None}
    with pytest.raises(ValueError, match="converged"):
        guard_of_converged_search(RefineResult(assignment={}, kpis={}, start="x", converged=False), default)


def test_a_move_tries_only_constants_near_the_zones_current_fraction():
    """With a neighbourhood of 0.1, a zone at 0.3 tries 0.2 and 0.4 (and the default and its policies), not 0.1
    or 0.5; further values are reached over sweeps."""
    tried: list[dict[str, str | None]] = []

    def evaluate(batch):
        tried.extend(a.assignment() for a in batch.values())
        return {label: fake_kpis(a.assignment()) for label, a in batch.items()}

    fractions = (0.1, 0.2, 0.3, 0.4, 0.5)
    cands = zone_candidates(ZONES, FLOORS, fractions=fractions, policies={"a": ["p"]})
    start = {"uniform 0.3": Assignment({z: fixed_id(0.3) for z in ZONES})}
    default = fake_kpis({})
    coordinate_search(
        ZONES, cands, start, evaluate, default, known={"uniform 0.3": fake_kpis(start["uniform 0.3"].assignment())},
        floors=FLOORS, neighbourhood=0.1, max_sweeps=1, descents=1, order=["a"],
    )  # fmt: skip
    assert sorted(map(str, (a["a"] for a in tried))) == sorted(map(str, [None, fixed_id(0.2), fixed_id(0.4), "p"]))


def test_no_assignment_is_simulated_twice_and_only_the_best_descent_goes_on():
    seen: list[tuple] = []

    def evaluate(batch):
        for a in batch.values():
            seen.append(tuple(sorted((z, c) for z, c in a.assignment().items() if c is not None)))
        return {label: fake_kpis(a.assignment()) for label, a in batch.items()}

    result, _ = _search(evaluate, max_runs=300, max_sweeps=5)
    assert len(seen) == len(set(seen)) == result.runs
    descended = {k: v for k, v in result.starts.items() if "descent_energy" in v}
    assert len(descended) == 2
    # the descent that lost after its first sweep made exactly one; the winner went on to convergence
    loser = next(k for k in descended if k != result.start)
    assert descended[loser]["descent_sweeps"] == 1 and descended[result.start]["descent_sweeps"] > 1
    assert result.converged


def _many_zone_problem(n: int, loops: int):
    zones = [f"z{i:02d}" for i in range(n)]
    # two kinds of zone (say perimeter and core), each kind wanting its own constant, the kinds mixed on the loops
    best = {z: 0.2 if i < n // 2 else 0.4 for i, z in enumerate(zones)}
    loop_of = {z: f"loop{i % loops}" for i, z in enumerate(zones)}

    def kpis(assignment):
        fr = {z: fixed_fraction(assignment.get(z)) or 0.3 for z in zones}  # the default acts like 0.3
        loop_max = {lp: max(fr[z] for z in zones if loop_of[z] == lp) for lp in set(loop_of.values())}
        total = 50.0 + sum(100 * (fr[z] - best[z]) ** 2 + 10 * fr[z] for z in zones) + 20 * sum(loop_max.values())
        carriers = {"gas_kwh": 0.0, "district_heating_kwh": 0.0, "district_cooling_kwh": 0.0, "other_fuels_kwh": 0.0}
        return {
            "total_kwh": total,
            "hvac_electricity_kwh": total,
            **carriers,
            "discomfort_kh": 1.0,
            "discomfort_total_kh": 86.0,
        }

    return zones, best, loop_of, kpis


def test_groups_hold_zones_of_one_loop_and_halve_each_sweep():
    zones, _, loop_of, _ = _many_zone_problem(10, 2)
    groups = move_groups(zones, 3, loop_of)
    assert sorted(z for g in groups for z in g) == sorted(zones)
    assert all(len({loop_of[z] for z in g}) == 1 and len(g) <= 3 for g in groups)
    assert move_groups(zones, 1, loop_of) == [[z] for z in zones]
    assert auto_group_size(15) == 1 and auto_group_size(86) == 8


def test_a_large_building_gains_within_fewer_runs_than_zones():
    """86 zones on 2 loops, visited by kind (as the default run's reheat orders them): moving groups first, the
    search goes well beyond the best uniform fraction with fewer runs than zones."""
    zones, best, loop_of, kpis = _many_zone_problem(86, 2)
    calls = []

    def evaluate(batch):
        calls.append(len(batch))
        return {label: kpis(a.assignment()) for label, a in batch.items()}

    fractions = (0.1, 0.2, 0.3, 0.4, 0.5)
    cands = zone_candidates(zones, {z: 0.1 for z in zones}, fractions=fractions)
    starts = {"default": Assignment({z: None for z in zones})}
    starts.update({f"uniform {f}": Assignment({z: fixed_id(f) for z in zones}) for f in fractions})
    default = kpis({})
    result = coordinate_search(
        zones, cands, starts, evaluate, default, known={"default": default}, floors={z: 0.1 for z in zones},
        loops=loop_of, max_runs=80, descents=1,
    )  # fmt: skip
    optimum = kpis({z: fixed_id(f) for z, f in best.items()})["total_kwh"]
    best_uniform = min(kpis({z: fixed_id(f) for z in zones})["total_kwh"] for f in fractions)
    assert result.runs == sum(calls) <= 80 < len(zones)
    assert any(m["zones_moved"] > 1 for m in result.moves)
    gained = (best_uniform - result.kpis["total_kwh"]) / (best_uniform - optimum)
    assert gained > 0.8, gained  # beyond the best uniform fraction, towards the per-zone optimum


def test_hand_backs_by_groups_find_the_zones_that_do_not_help_in_fewer_runs_than_zones():
    zones = [f"z{i:02d}" for i in range(64)]
    harmful = {"z03", "z04", "z40"}  # handing these back gains; every other zone's policy helps
    runs = []

    def gains(groups):
        runs.append(len(groups))
        return [sum(2.0 if z in harmful else -1.0 / len(g) for z in g) - (0 if any(z in harmful for z in g) else 0.5)
                for g in groups]  # fmt: skip

    out = hand_back_search(move_groups(zones, 8), gains)
    assert set(out) == harmful and all(together == 1 for _, together in out.values())
    assert sum(runs) < len(zones)
    assert hand_back_search(move_groups(zones, 1), gains).keys() == harmful  # one zone a run: the same answer
    whole = hand_back_search([["a", "b"]], lambda groups: [1.0 if len(g) == 2 else -1.0 for g in groups])
    assert whole == {"a": (1.0, 2), "b": (1.0, 2)}  # neither alone helps, together they go back


def test_a_run_stopped_by_its_wall_limit_is_never_accepted():
    """The search's evaluator gives a stopped run infinite KPIs (``_simulator``): the best zone constant, stopped,
    must be passed over for the next best, and the result stays finite."""
    stopped = {"b": fixed_id(BEST["b"])}

    def evaluate(batch):
        out = {}
        for label, a in batch.items():
            k = fake_kpis(a.assignment())
            if all(a.assignment().get(z) == c for z, c in stopped.items()):
                k = {key: math.inf for key in k}
            out[label] = k
        return out

    result, default = _search(evaluate, max_runs=300, max_sweeps=5)
    assert result.assignment["b"] != stopped["b"]
    assert math.isfinite(result.kpis["total_kwh"]) and result.kpis["total_kwh"] < default["total_kwh"]
    assert json.loads(json.dumps(result.to_dict(), allow_nan=False))["format"] == "bsel-refinement/1"


def test_running_ahead_fills_the_parallel_runs_and_decides_the_same():
    """With ``parallel=2`` a batch with fewer new runs is filled with the next groups' moves: the search takes the
    same moves to the same end (its decisions use only runs of the current assignment) in fewer batches."""
    zones, _best, loop_of, kpis = _many_zone_problem(24, 2)
    fractions = (0.1, 0.2, 0.3, 0.4, 0.5)
    cands = zone_candidates(zones, {z: 0.1 for z in zones}, fractions=fractions)
    starts = {"default": Assignment({z: None for z in zones})}
    starts.update({f"uniform {f}": Assignment({z: fixed_id(f) for z in zones}) for f in fractions})
    default = kpis({})
    outcomes = {}
    for parallel in (1, 2):
        batches: list[int] = []

        def evaluate(batch, batches=batches):
            batches.append(len(batch))
            return {label: kpis(a.assignment()) for label, a in batch.items()}

        result = coordinate_search(
            zones, cands, starts, evaluate, default, known={"default": default}, floors={z: 0.1 for z in zones},
            loops=loop_of, max_runs=2000, max_sweeps=6, descents=1, group_size=4, parallel=parallel,
        )  # fmt: skip
        outcomes[parallel] = (result, batches)
    (one, one_batches), (two, two_batches) = outcomes[1], outcomes[2]
    assert two.assignment == one.assignment and two.kpis == one.kpis and two.converged
    assert [(m["zone"], m["after"]) for m in two.moves] == [(m["zone"], m["after"]) for m in one.moves]
    assert len(two_batches) < len(one_batches) and two.runs >= one.runs
    assert sum(1 for n in two_batches if n == 1) < sum(1 for n in one_batches if n == 1)
