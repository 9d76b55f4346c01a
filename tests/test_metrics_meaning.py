"""Issue 23, class 8: metrics that say what they mean (recovery per fault kind, the stuck
optimum, the filter's consistency test, a default comms timeout that notices a silent loss)."""
from __future__ import annotations

import numpy as np
import pytest

from maacc_mj import runner
from maacc_mj.comms import CommsSpec
from maacc_mj.resilience import cvt_optimum
from maacc_mj.scenario import load_scenario

pytestmark = pytest.mark.physics


def _faulted(fault, duration=40.0, **more):
    ov = {"sim.duration": duration, "execution.reference": "none", "faults": [dict(at=10.0, agent=2, **fault)]}
    ov.update(more)
    return runner.run(load_scenario("static_density", ov), progress=False).summary["effects"]["faults"][0]


def test_a_bias_that_never_moves_h_has_no_recovery_time_but_a_reason_and_a_true_error_time():
    f = _faulted({"kind": "sensor_bias", "offset": [0.03, 0.0]})
    assert f["recovery_time"] is None and "never left" in f["recovery_time_reason"]
    assert f["true_error_recovery_time"] is None and "believes its position 0.03 m" in f["true_error_recovery_reason"]


def test_a_loss_recovers_in_h_and_in_true_error():
    f = _faulted({"kind": "loss"}, duration=40.0)
    assert f["recovery_time"] is not None and f["recovery_time"] > 0 and "recovery_time_reason" not in f
    assert f["true_error_recovery_time"] is not None


def test_the_stuck_optimum_holds_the_frozen_agent_fixed():
    sc = load_scenario("static_density")
    from maacc_mj.loop import ClosedLoop

    loop = ClosedLoop(sc)
    p0 = np.array(sc.agents.positions)
    cov = lambda q: loop.coverage(q, 0.0)
    fixed = np.array([False, False, True, False, False])
    p, cs, _ = cvt_optimum(p0, cov, tol=1e-7, fixed=fixed)
    assert np.array_equal(p[2], p0[2])
    free = np.linalg.norm(np.asarray(cs.gen_centroids) - p, axis=1)[~fixed]
    assert free.max() < 1e-6
    q, cs_free, _ = cvt_optimum(p0, cov, tol=1e-7)
    assert cs.H_norm < cs_free.H_norm   # the constrained optimum is lower: it is what a stuck team can reach
    f = _faulted({"kind": "stuck"}, duration=20.0, **{"faults": [{"at": 2.0, "agent": 2, "kind": "stuck"}]})
    assert f["held_fixed"] == [2]


def test_default_comms_timeout_is_finite_and_notices_a_silent_loss():
    assert CommsSpec().effective_timeout(1.0) == 10.0
    assert CommsSpec(period=2.0, latency=0.5).effective_timeout(1.0) == 22.0
    assert CommsSpec(timeout=0.0).effective_timeout(1.0) is None
    assert CommsSpec(drop=0.5).effective_timeout(1.0) == 14.0 and CommsSpec(drop=0.8).effective_timeout(1.0) == 42.0
    assert CommsSpec(drop=1.0).effective_timeout(1.0) is None
    ov = {"sim.duration": 45.0, "execution.mode": "distributed", "execution.reference": "none",
          "comms.drop": 0.0, "faults": [{"at": 15.0, "agent": 2, "kind": "loss"}]}
    noticed = runner.run(load_scenario("static_density", ov), progress=False).summary["effects"]
    never = runner.run(load_scenario("static_density", {**ov, "comms.timeout": 0.0}),
                       progress=False).summary["effects"]
    assert noticed["true_final_max_error"] < 0.01 < never["true_final_max_error"]


def test_consistency_uses_the_time_averaged_bounds():
    sc = load_scenario("thesis_one_target_noisy_tracking", {"sim.duration": 30.0, "tracking.consistency_runs": 20,
                                                           "execution.reference": "none"})
    mc = runner.run(sc, progress=False).summary["effects"]["tracking"]["monte_carlo"]
    lo, hi = mc["bounds_95_time_average"]
    assert mc["bounds_95"][0] < lo < hi < mc["bounds_95"][1]   # narrower: an average of M·N values
    assert mc["consistent"] == bool(lo <= mc["anees_mean"] <= hi)
    assert 0.0 <= mc["fraction_inside"] <= 1.0


def test_age_scaled_lloyd_is_lloyd_with_fresh_information_and_slower_with_stale():
    base = {"sim.duration": 6.0, "execution.mode": "distributed", "execution.reference": "none"}
    fresh = load_scenario("static_density", base)
    a = runner.run(fresh, "lloyd", progress=False).metrics["commands"]
    b = runner.run(fresh, "lloyd", params={"age_scaled": True}, progress=False).metrics["commands"]
    np.testing.assert_array_equal(a, b)
    from maacc_mj.controllers.lloyd import Lloyd
    from maacc_mj.loop import ClosedLoop

    loop = ClosedLoop(load_scenario("static_density", {**base, "comms.latency": 2.0}))
    obs = loop.reset()
    for _ in range(4):
        loop.apply(Lloyd().act(obs))
        loop.advance()
        obs = loop.observe()
    d = np.array([b.mean_age for b in obs.beliefs]) / obs.control_period
    assert d.min() >= 2.0
    np.testing.assert_allclose(Lloyd(age_scaled=True).act(obs), Lloyd().act(obs) / (1 + d)[:, None])
    with pytest.raises(Exception, match="age_scaled"):
        runner.run(fresh, "lloyd", params={"age_scaled": "yes"}, progress=False)
