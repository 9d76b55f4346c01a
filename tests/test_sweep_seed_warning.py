"""A sweep over seeds warns when the seed changes nothing: a scenario without random elements
run by a law that ignores the seed gives identical replicates."""
from __future__ import annotations

from maacc_mj.commands.sweep import warn_idle_seeds
from maacc_mj.effects import random_elements
from maacc_mj.scenario import load_scenario
from maacc_mj.sweep.spec import grid, resolve


def test_random_elements():
    assert random_elements(load_scenario("thesis_one_target_linear")) == []
    assert random_elements(load_scenario("thesis_one_target_lossy_comms")) == ["comms.drop"]
    assert random_elements(load_scenario("thesis_one_target_noisy_tracking")) != []
    assert random_elements(load_scenario("thesis_one_target_agent_loss")) == []  # a fault is scripted


def test_seeds_of_a_deterministic_scenario_warn(capsys):
    tasks = resolve(grid(["thesis_one_target_linear"], ["lloyd", "maacc_pi"], seeds=range(3)))
    (msg,) = warn_idle_seeds(tasks)
    assert "thesis_one_target_linear has no random elements" in msg and "lloyd ignore the seed" in msg
    assert "maacc_pi" not in msg  # its exploration follows the seed
    assert msg in capsys.readouterr().err


def test_seeds_that_matter_or_one_seed_do_not_warn():
    assert warn_idle_seeds(resolve(grid(["thesis_one_target_lossy_comms"], ["lloyd"], seeds=range(3)))) == []
    assert warn_idle_seeds(resolve(grid(["thesis_one_target_linear"], ["lloyd"], seeds=[0],
                                        params={"controller.kp": [0.5, 1.0]}))) == []
    # drops in some cells only: the drop-free cell's seeds are replicates
    msgs = warn_idle_seeds(resolve(grid(["thesis_one_target_lossy_comms"], ["lloyd"], seeds=range(2),
                                        params={"comms.drop": [0.0, 0.5]})))
    assert len(msgs) == 1
