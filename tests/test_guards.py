"""Containment and physics guards (maacc_mj.guards, issue 14 item 2): no agent leaves Ω at any
commanded speed; what cannot be held is an error naming agent, time and controller; MuJoCo's
warnings are errors, not a reset and a stray MUJOCO_LOG.TXT; summary.json is strict JSON."""
from __future__ import annotations

import json
import pickle
import warnings

import numpy as np
import pytest

from maacc_mj.controllers.base import ControllerError
from maacc_mj.errors import RunError
from maacc_mj.guards import (
    ActTimeout,
    ContainmentError,
    PhysicsError,
    SpeedLimitWarning,
    containment_speed,
    limit_speed,
)
from maacc_mj.loop import ClosedLoop
from maacc_mj.outputs import write_json
from maacc_mj.runner import run
from maacc_mj.scenario import load_scenario, parse_scenario

SQUARE = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]]


def box(**agents) -> object:
    raw = {"name": "box", "workspace": {"vertices": SQUARE},
           "agents": {"positions": [[1.5, 1.5]], **agents},
           "sim": {"duration": 10.0, "control_period": 0.5, "physics_step": 0.005}}
    return parse_scenario(raw)


def drive(loop: ClosedLoop, u: np.ndarray, seconds: float) -> np.ndarray:
    """Hold ``u`` for ``seconds`` through the loop; every physics step's positions (s, n, 2)."""
    loop.reset()
    qs = []
    for _ in range(int(round(seconds / loop.dt))):
        loop.apply(u, "driver")
        log = loop.advance()
        qs.append(log.qpos[:, loop.world.index.qpos_xy])
    return np.concatenate(qs)


# ------------------------------------------------------------------ the speed bound


def test_limit_speed_keeps_direction_and_leaves_slow_rows_bit_for_bit():
    u = np.array([[0.3, -0.4], [30.0, 40.0], [1e200, -1e200], [1e308, 1e308], [0.0, 0.0]])
    out, over = limit_speed(u, 5.0)
    assert over.tolist() == [False, True, True, True, False]
    assert out[0].tobytes() == u[0].tobytes() and out[4].tobytes() == u[4].tobytes()
    np.testing.assert_allclose(out[1], [3.0, 4.0])
    np.testing.assert_allclose(out[2], 5.0 * np.array([1.0, -1.0]) / np.sqrt(2))  # no overflow to 0
    np.testing.assert_allclose(out[3], 5.0 * np.array([1.0, 1.0]) / np.sqrt(2))  # its norm is inf
    slow = np.array([[0.1, 0.2]])
    assert limit_speed(slow, 5.0)[0] is slow


def test_containment_speed_is_half_a_radius_per_physics_step():
    assert containment_speed(0.04, 0.005) == pytest.approx(4.0)
    loop = ClosedLoop(box())
    assert loop.speed_bound == pytest.approx(4.0)  # thesis hulls: kv h / m = 0.1 < 1
    stiff = ClosedLoop(box(kv=2000.0))  # a servo that reaches the command within a step
    assert stiff.speed_bound == pytest.approx(4.0 / 10.0)


# ------------------------------------------------------------------ containment


@pytest.mark.parametrize("speed", [6.0, 8.0, 12.0, 100.0, 1e6, 1e200])
@pytest.mark.parametrize("heading_deg", [0.0, 45.0, 200.0])
def test_no_commanded_speed_takes_an_agent_out(speed, heading_deg):
    """Before: 8 m/s went through the 5 cm box walls, 1e200 was zeroed by MuJoCo."""
    loop = ClosedLoop(box())
    d = np.array([np.cos(np.deg2rad(heading_deg)), np.sin(np.deg2rad(heading_deg))])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        q = drive(loop, speed * d[None], 2.0)
    assert loop.scenario.workspace.contains(q.reshape(-1, 2)).all()
    A, b = loop.scenario.workspace.halfplanes()
    assert (q.reshape(-1, 2) @ A.T - b).max() < -0.2 * loop.scenario.agents.radius  # the centre stays well in
    assert np.abs(q).max() < 3.0  # it went to the wall (not zeroed, not reset)
    assert [w.category for w in caught] == [SpeedLimitWarning]  # once per episode, visibly
    assert "clamped to 4 m/s" in str(caught[0].message) and "'driver'" in str(caught[0].message)


def test_lloyd_at_kp_8_stays_inside_and_records_what_it_applied():
    """Before: agents ended 4.3 cm outside Ω with exit 0 (thesis_three_targets_linear, kp = 8)."""
    sc = load_scenario("thesis_three_targets_linear", {"sim.duration": 12.0})
    with pytest.warns(SpeedLimitWarning):
        r = run(sc, "lloyd", params={"kp": 8.0}, progress=False)
    m = r.metrics
    ws = sc.workspace
    qpos = m["trace_qpos"]
    idx = r.world.index
    assert ws.contains(m["positions"].reshape(-1, 2)).all()
    assert ws.contains(qpos[:, idx.qpos_xy].reshape(-1, 2)).all()
    speed = np.linalg.norm(m["applied_commands"], axis=-1)
    assert speed.max() == pytest.approx(4.0) and np.linalg.norm(m["commands"], axis=-1).max() > 6.0
    expect, _ = limit_speed(m["commands"].reshape(-1, 2), 4.0)  # every row, the last one too
    np.testing.assert_array_equal(m["applied_commands"].reshape(-1, 2), expect)


def test_applied_commands_of_the_last_row_are_what_would_have_been_applied():
    sc = load_scenario("static_density", {"sim.duration": 4.0, "agents.max_speed": 0.05})
    r = run(sc, "lloyd", progress=False)
    u, a = r.metrics["commands"], r.metrics["applied_commands"]
    assert np.linalg.norm(u[-1], axis=1).max() > 0.05  # the last row's command exceeds the limit
    np.testing.assert_allclose(np.linalg.norm(a, axis=-1).max(), 0.05)
    scale = np.minimum(1.0, 0.05 / np.linalg.norm(u, axis=-1, keepdims=True))
    np.testing.assert_allclose(a, u * scale, rtol=1e-12)


class Teleport:
    """A command hook that moves agent ``agent`` to ``where`` before the physics of step ``k``."""

    def __init__(self, k: int, agent: int, where):
        self.k, self.agent, self.where = k, agent, where

    def command(self, loop, u):
        if loop.k == self.k:
            w = loop.world
            w.data.qpos[w.index.qpos_xy[self.agent]] = self.where
        return u


def test_an_agent_outside_is_an_error_naming_agent_time_and_controller():
    sc = load_scenario("static_density", {"sim.duration": 6.0})
    loop = ClosedLoop(sc, hooks=[Teleport(3, 2, [-0.5, 1.0])])
    loop.reset()
    with pytest.raises(ContainmentError) as ei:
        for _ in range(6):
            loop.apply(np.zeros((5, 2)), "lloyd")
            loop.advance()
    e = ei.value
    assert (e.controller, e.agent) == ("lloyd", 2)
    assert e.t == pytest.approx(3.005)  # the first physics step after the teleport
    assert e.position[0] < 0.05 - 0.3 and e.outside > 0.3  # put at x = -0.5, the edge is x = 0.05
    msg = str(e)
    assert "'lloyd' at t = 3.005 s (agent 2)" in msg and "outside Ω" in msg
    again = pickle.loads(pickle.dumps(e))  # a sweep's worker sends it back intact
    assert type(again) is ContainmentError and str(again) == msg and again.agent == 2
    assert isinstance(e, RunError) and e.source == sc.source and e.agents == (2,)


def test_containment_error_through_the_runner_and_the_cli(tmp_path, capsys, monkeypatch):
    from maacc_mj import cli
    from maacc_mj import loop as loop_mod

    original = loop_mod.ClosedLoop.__init__

    def with_teleport(self, scenario, *, hooks=(), world=None):
        original(self, scenario, hooks=[*hooks, Teleport(2, 4, [5.0, 5.0])], world=world)

    monkeypatch.setattr(loop_mod.ClosedLoop, "__init__", with_teleport)
    code = cli.main(["run", "static_density", "--set", "sim.duration=5", "--out", str(tmp_path / "o"),
                     "--quiet", "--no-figures"])
    err = capsys.readouterr().err
    assert code == 2 and "'lloyd' at t = 2.005 s (agent 4)" in err and "left the workspace" in err
    assert not (tmp_path / "o" / "summary.json").exists()


# ------------------------------------------------------------------ MuJoCo warnings


class Kick:
    """A command hook that gives agent 1 an absurd velocity at step ``k`` (MuJoCo: BADQVEL)."""

    def __init__(self, k: int, value: float = 1e12):
        self.k, self.value = k, value

    def command(self, loop, u):
        if loop.k == self.k:
            w = loop.world
            w.data.qvel[w.index.dof_xy[1, 0]] = self.value
        return u


def test_mujoco_warnings_are_errors_and_leave_no_log_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sc = load_scenario("static_density", {"sim.duration": 4.0})
    loop = ClosedLoop(sc, hooks=[Kick(2)])
    loop.reset()
    with pytest.raises(PhysicsError) as ei:
        for _ in range(4):
            loop.apply(np.zeros((5, 2)), "tester")
            loop.advance()
    e = ei.value
    assert e.warning == "BADQVEL" and e.agent == 1 and e.controller == "tester"
    assert e.t == pytest.approx(2.0)  # the period whose physics warned (MuJoCo reset its clock)
    assert "Inf or huge value in QVEL" in str(e) and "at t = 2.000 s (agent 1)" in str(e)
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT
    assert str(pickle.loads(pickle.dumps(e))) == str(e)
    import mujoco

    assert mujoco.get_mju_user_warning() is None  # the handler is put back


def test_non_finite_command_after_the_hooks_is_refused():
    class Nan:
        def command(self, loop, u):
            return np.full_like(u, np.nan)

    loop = ClosedLoop(box(), hooks=[Nan()])
    loop.reset()
    with pytest.raises(ControllerError, match="non-finite command .* after the command hooks"):
        loop.apply(np.zeros((1, 2)), "ctl")


# ------------------------------------------------------------------ strict JSON


def test_summary_json_never_holds_nan_or_infinity(tmp_path):
    p = tmp_path / "s.json"
    write_json(p, {"a": float("inf"), "b": np.array([np.nan, 1.5]), "c": np.float64(-np.inf),
                   "d": {"e": [1, float("nan")]}, "f": np.int64(3), "g": True, "h": None})

    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    data = json.loads(p.read_text(), parse_constant=refuse)
    assert data == {"a": None, "b": [None, 1.5], "c": None, "d": {"e": [1, None]}, "f": 3, "g": True, "h": None}


def test_errors_pickle_with_their_fields():
    e = PhysicsError("f.toml", "c", 1.0, "BADQACC", "huge", 3)
    again = pickle.loads(pickle.dumps(e))
    assert again.agent == 3 and again.agents == (3,) and str(again) == str(e) and isinstance(again, RunError)
    t = pickle.loads(pickle.dumps(ActTimeout(0.5)))
    assert t.seconds == 0.5 and "0.5 s" in str(t)


def test_containment_check_names_the_first_point_beyond_the_tolerance():
    """A point on ∂Ω within the boundary tolerance is inside; the error names the first
    (time, agent) beyond it, with its distance, and a NaN position counts as outside."""
    from maacc_mj.geometry import Workspace
    from maacc_mj.guards import check_containment

    ws = Workspace([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])
    tol = ws.boundary_tol
    q = np.full((3, 4, 2), 0.5)
    q[0, 0] = (1.0 + 0.5 * tol, 0.5)     # just beyond the line, within the tolerance: inside
    check_containment(ws, q, np.array([0.0, 1.0, 2.0]), "lloyd")
    q[1, 2] = (0.5, 1.0 + 1e-3)          # the first offender
    q[2, 1] = (-0.2, 0.5)
    with pytest.raises(ContainmentError) as info:
        check_containment(ws, q, np.array([0.0, 1.0, 2.0]), "lloyd")
    e = info.value
    assert (e.t, e.agent) == (1.0, 2) and e.outside == pytest.approx(1e-3, rel=1e-9)
    q[1, 2] = 0.5
    q[0, 3] = np.nan
    with pytest.raises(ContainmentError) as info:
        check_containment(ws, q, np.array([0.0, 1.0, 2.0]), "lloyd")
    assert (info.value.t, info.value.agent) == (0.0, 3)


@pytest.mark.parametrize("seed", range(6))
def test_containment_bounding_boxes_decide_as_every_point_does(seed, monkeypatch):
    """Trajectories that graze the edges of a rotated convex polygon (some within the
    tolerance, some just beyond it, some NaN): the check, which first tests each agent's
    bounding box, decides as the per-point test alone (the box test switched off) does."""
    from maacc_mj import guards
    from maacc_mj.geometry import Workspace
    from maacc_mj.guards import check_containment

    def outcome():
        try:
            check_containment(ws, q, times, "lloyd")
        except ContainmentError as e:
            return (e.t, e.agent, e.outside)
        return None

    rng = np.random.default_rng(seed)
    ang = np.linspace(0, 2 * np.pi, 7)[:-1] + 0.3
    ws = Workspace(np.column_stack([np.cos(ang), np.sin(ang)]).tolist())
    A, b = ws.halfplanes()
    steps, n = 40, guards.BOX_MIN_AGENTS + 8  # enough agents for the boxes to be tried
    q = rng.uniform(-0.5, 0.5, (steps, n, 2))
    times = np.arange(steps) * 0.01
    if seed % 3:  # put some points exactly on, within and beyond the tolerance of an edge
        k = rng.integers(len(A), size=5)
        for j, kk in enumerate(k):
            s, i = rng.integers(steps), rng.integers(n)
            base = q[s, i] - (A[kk] @ q[s, i] - b[kk]) * A[kk]  # on the edge's line
            q[s, i] = base + A[kk] * ws.boundary_tol * (0.5, 1.0, 1.5, 3.0, -1.0)[j]
    if seed == 5:
        q[7, 3] = np.nan
    got = outcome()
    with monkeypatch.context() as mp:
        mp.setattr(guards, "_boxes_inside", lambda *a: False)
        want = outcome()
    assert got == want
    inside = q.copy()  # the same points pulled well inside: the boxes decide, nothing raises
    inside *= 0.5
    inside[np.isnan(inside)] = 0.0
    assert guards._boxes_inside(inside, A, b + ws.boundary_tol)
    check_containment(ws, inside, times, "lloyd")


def test_mujoco_warning_blocks_in_several_threads_put_the_handler_back():
    """MuJoCo's warning handler is process-wide: blocks overlapping in threads (a sweep on a
    thread pool) must neither mix up their warnings nor leave a block's handler installed.
    Order: block 0 enters, block 1 enters, both warn, block 0 ends, block 1 ends."""
    import threading

    import mujoco

    from maacc_mj.guards import mujoco_warnings

    in0, in1, warned, out0 = (threading.Event() for _ in range(4))
    both = threading.Barrier(2)
    got: dict[int, list[str]] = {}

    def block(i: int) -> None:
        if i == 1:
            in0.wait(10)
        with mujoco_warnings() as caught:
            (in0 if i == 0 else in1).set()
            in1.wait(10)
            both.wait(10)
            handler = mujoco.get_mju_user_warning()
            handler(f"warning {i}")  # as MuJoCo calls it, in this thread
            both.wait(10)
            if i == 1:
                out0.wait(10)
            got[i] = list(caught)
        if i == 0:
            out0.set()

    threads = [threading.Thread(target=block, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    assert got == {0: ["warning 0"], 1: ["warning 1"]}
    assert mujoco.get_mju_user_warning() is None


def test_warning_counts_are_each_warnings_number():
    import mujoco

    from maacc_mj.guards import warning_counts

    xml = "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.warning[2].number = 3
    d.warning[5].number = 1
    got = warning_counts(d)
    np.testing.assert_array_equal(got, [w.number for w in d.warning])
    d.warning[2].number = 4  # a copy, not a view of MjData
    assert got[2] == 3
