"""Scenario files: every shipped one loads; every kind of bad input fails with one clear message."""

from __future__ import annotations

import subprocess
import sys

import pytest

from contracts.scenario import Scenario, ScenarioError, load_scenario, scenario_to_toml, shipped_scenarios


def test_shipped_scenarios_include_paper_demo_test():
    assert {"paper", "demo", "test"} <= set(shipped_scenarios())


@pytest.mark.parametrize("name", shipped_scenarios())
def test_every_shipped_scenario_loads_and_round_trips(name, tmp_path):
    sc = load_scenario(name)
    assert isinstance(sc, Scenario) and sc.name == name
    p = tmp_path / "resolved.toml"
    p.write_text(scenario_to_toml(sc))
    assert load_scenario(p) == sc


def test_paper_scenario_matches_the_paper():
    sc = load_scenario("paper")
    assert (sc.map.width_cells, sc.map.height_cells, sc.fire.n_initial, sc.map.n_terrains) == (100, 100, 30, 10)
    assert sc.scouts.count + sc.tankers.count == 5
    assert (sc.fire.r_mean, sc.fire.r_std, sc.fire.u_mean, sc.fire.u_std) == (6.0, 3.0, 5.0, 2.0)


def _write(tmp_path, text):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, words",
    [
        ("[fire]\nn_intial = 3\n", ["[fire]", "unknown key 'n_intial'", "n_initial"]),
        ("colour = 'red'\n", ["unknown top-level key 'colour'"]),
        ("[fire]\nn_initial = 'many'\n", ["[fire] n_initial", "must be an integer", "'many'"]),
        ("[map]\ncell_size_m = true\n", ["[map] cell_size_m", "must be a number"]),
        ("[fire]\nn_initial = 2.5\n", ["[fire] n_initial", "must be an integer"]),
        ("[scouts]\ndetection_probability = 1.5\n", ["[scouts] detection_probability", "above its maximum 1.0"]),
        ("[map]\nwidth_cells = 0\n", ["[map] width_cells", "below its minimum 1"]),
        ("[mission]\nexploration_pattern = 'zigzag'\n", ["exploration_pattern", "'zigzag'", "'spiral'"]),
        ("[tankers]\nv_min_m_s = 90.0\nv_max_m_s = 80.0\n", ["[tankers]", "v_min_m_s must not exceed v_max_m_s"]),
        ("[scouts]\nfov_cells = 4\n", ["fov_cells = 4 must be odd"]),
        ("map = 3\n", ["[map] must be a table"]),
        ("[fire\nn_initial = 3\n", ["bad.toml", "not valid TOML"]),
        ("[sim]\njsbsim_rate_hz = 120.0\nautopilot_rate_hz = 50.0\n", ["autopilot_rate_hz must divide"]),
    ],
)
def test_bad_scenarios_fail_with_a_message_naming_the_field(tmp_path, text, words):
    with pytest.raises(ScenarioError) as err:
        load_scenario(_write(tmp_path, text))
    msg = str(err.value)
    assert "bad.toml" in msg
    for w in words:
        assert w in msg, msg


def test_missing_scenario_names_the_shipped_ones():
    with pytest.raises(ScenarioError) as err:
        load_scenario("no-such-scenario")
    assert "no-such-scenario" in str(err.value) and "demo" in str(err.value) and "paper" in str(err.value)


def test_replace_validates_too():
    sc = load_scenario("test")
    assert sc.replace(**{"fire.n_initial": 5}).fire.n_initial == 5
    with pytest.raises(ScenarioError):
        sc.replace(**{"fire.n_initial": -1})


def test_cli_reports_a_bad_scenario_without_traceback(tmp_path):
    p = _write(tmp_path, "[fire]\nbogus = 1\n")
    proc = subprocess.run([sys.executable, "-m", "sitl.worldrun", "--scenario", str(p), "--duration-s", "1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "unknown key 'bogus'" in proc.stderr and "Traceback" not in proc.stderr


def test_cli_runs_the_world_for_real():
    proc = subprocess.run([sys.executable, "-m", "sitl.worldrun", "--scenario", "test", "--duration-s", "120",
                           "--step-s", "60"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("t=")]
    assert len(lines) == 2 and "alive=" in lines[-1]


def test_referee_keys_agree_with_the_ground_stations_contract():
    import contracts.bus as bus
    import contracts.topics as topics
    import sitl.referee as referee

    assert referee.KEY_TRUTH_FIRES == topics.KEY_TRUTH_FIRES
    assert referee.KEY_TRUTH_EVENTS == topics.KEY_TRUTH_EVENTS
    assert referee.DEFAULT_ZENOH_CONNECT == bus.DEFAULT_LISTEN
