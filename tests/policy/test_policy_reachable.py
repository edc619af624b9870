"""The reachable-polygon option through the environment and the evaluation CLI (``--set``)."""

from __future__ import annotations

import json

from contracts.scenario import load_scenario
from planner.types import CUT_REASONS
from policy.calibrate import plan_cuts
from policy.discrete_event import FirefightCore
from policy.evaluate import main as evaluate_main


def test_the_scenario_option_reaches_the_environment_and_is_counted():
    on = load_scenario("test", **{"mission.reachable_rule": "step", "mission.reachable_dt_s": 1.0})
    assert FirefightCore(on).pcfg.reachable_rule == "step"
    assert FirefightCore(load_scenario("test")).pcfg.reachable_rule == "off"
    got = plan_cuts(on, "myopic", 2, 1)
    assert got["lists"] > 0 and set(got["cut"]) <= {str(c) for c in CUT_REASONS}
    assert sum(got["cut"].values()) == got["lists"] and 0.0 <= got["share_reachable"] <= 1.0
    assert "reachable" not in plan_cuts(load_scenario("test"), "myopic", 2, 1)["cut"]


def test_evaluate_passes_scenario_overrides(tmp_path):
    rc = evaluate_main(["--scenario", "test", "--trials", "2", "--policies", "myopic", "--seed", "1",
                        "--set", "mission.reachable_rule=leg", "--report", str(tmp_path / "r"),
                        "--json", str(tmp_path / "r.json"), "--quiet"])
    assert rc == 0 and "mission.reachable_rule=leg" in (tmp_path / "r" / "EVALUATION.md").read_text()
    assert json.loads((tmp_path / "r.json").read_text())["trials"] == 2
    bad = evaluate_main(["--scenario", "test", "--trials", "2", "--policies", "myopic", "--set",
                         "mission.reachable_rule=always", "--report", str(tmp_path / "b"), "--quiet"])
    assert bad == 2


def test_the_ground_station_reads_the_same_option():
    from mission.planning import PlannerBridge

    sc = load_scenario("test", **{"mission.reachable_rule": "leg"})
    assert PlannerBridge(sc).config == FirefightCore(sc).pcfg and PlannerBridge(sc).config.reachable_rule == "leg"
