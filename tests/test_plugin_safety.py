"""Plug-ins cannot corrupt a run (issue 14 item 3): read-only observations, real-number
commands, one-line load failures, SystemExit/KeyboardInterrupt semantics, the act() time limit."""
from __future__ import annotations

import dataclasses
import textwrap
import threading
import time

import numpy as np
import pytest

from maacc_mj import cli
from maacc_mj.controllers.base import ControllerError, ControllerLoadError, ControllerNotFound, resolve_controller
from maacc_mj.runner import run
from maacc_mj.scenario import ScenarioError, load_scenario


@pytest.fixture(scope="module")
def short():
    return load_scenario("static_density", {"sim.duration": 4.0})


class Recorder:
    """Keeps every observation and local view it is given; commands zero."""

    def __init__(self):
        self.seen = []

    def reset(self, ctx):
        pass

    def act(self, obs):
        self.seen.append((obs, [obs.local_view(i) for i in range(obs.n_agents)]))
        return np.zeros((obs.n_agents, 2))


def _arrays(obj):
    """Every ndarray an observation, its coverage or a local view hands out (name, array)."""
    out = []
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            out.append((f.name, v))
        elif isinstance(v, (list, tuple)):
            out += [(f"{f.name}[{i}]", x) for i, x in enumerate(v) if isinstance(x, np.ndarray)]
        elif dataclasses.is_dataclass(v):
            out += [(f"{f.name}.{n}", a) for n, a in _arrays(v)]
    return out


def test_every_array_a_controller_is_handed_is_read_only(short):
    """Before: obs.positions and obs.velocities were writable and recorded after act()."""
    ctrl = Recorder()
    run(short, ctrl, progress=False)
    obs, views = ctrl.seen[2]
    named = _arrays(obs) + [(f"local_view.{n}", a) for v in views for n, a in _arrays(v)]
    cs = obs.coverage.centroid_set("plain")
    named += [(f"centroid_set.{k}", getattr(cs, k)) for k in cs._fields if isinstance(getattr(cs, k), np.ndarray)
              and k != "jac_diag"]  # jac_diag is computed on each call: the caller's own copy
    assert {"positions", "velocities", "target_positions", "coverage.cells[0]", "coverage.neighbors[0]",
            "local_view.neighbor_positions", "local_view.J_ij"} <= {n for n, _ in named}
    writable = [n for n, a in named if a.flags.writeable]
    assert writable == []
    with pytest.raises(ValueError, match="read-only"):
        obs.positions[0, 0] = 99.0
    assert isinstance(obs.coverage.cells, tuple) and isinstance(obs.coverage.neighbors, tuple)


def test_a_controller_that_writes_into_its_observation_changes_nothing_recorded(short):
    class Vandal(Recorder):
        def act(self, obs):
            for arr in (obs.positions, obs.velocities, obs.target_positions):
                try:
                    arr += 1.0
                except ValueError:
                    pass
            return super().act(obs)

    a = run(short, Vandal(), progress=False).metrics
    b = run(short, Recorder(), progress=False).metrics
    for k in ("positions", "velocities", "targets", "errors"):
        np.testing.assert_array_equal(a[k], b[k])


def test_info_arrays_are_copied_when_recorded(short):
    """Before: an info() array the controller kept and changed rewrote every recorded row."""

    class Counter(Recorder):
        def __init__(self):
            super().__init__()
            self.count = np.zeros(1)

        def act(self, obs):
            self.count += 1  # in place: the same array every step
            return super().act(obs)

        def info(self):
            return {"count": self.count}

    m = run(short, Counter(), progress=False).metrics
    np.testing.assert_array_equal(m["info_count"][:, 0], np.arange(1, len(m["t"]) + 1))


# ------------------------------------------------------------------ commands are real numbers


@pytest.mark.parametrize("make, what", [
    (lambda n: np.full((n, 2), "0.1"), "strings"),
    (lambda n: [["0", "0"]] * n, "strings"),
    (lambda n: np.zeros((n, 2)) + 0j, "complex numbers"),
    (lambda n: np.ones((n, 2), dtype=bool), "booleans"),
    (lambda n: np.array([[0.0, None]] * n), "Python objects"),
    (lambda n: "fast", "strings"),
])
def test_commands_must_be_real_numbers(short, make, what):
    """Before: strings of digits and booleans were converted, complex lost its imaginary part."""

    class Odd(Recorder):
        def act(self, obs):
            return make(obs.n_agents)

    with pytest.raises(ControllerError, match=f"returned {what} .*not real numbers") as ei:
        run(short, Odd(), progress=False)
    assert ei.value.t == 0.0


def test_integer_and_single_precision_commands_are_real(short):
    class Ints(Recorder):
        def act(self, obs):
            return np.zeros((obs.n_agents, 2), dtype=np.int32) if obs.t < 2 else np.zeros((obs.n_agents, 2), np.float32)

    run(short, Ints(), progress=False)


# ------------------------------------------------------------------ loading and constructing

BROKEN = {
    "syntax": ("def broken(:\n", "SyntaxError"),
    "raises_on_import": ("raise RuntimeError('no GPU here')\n", "RuntimeError: no GPU here"),
    "exits_on_import": ("import sys\nsys.exit(3)\n", "SystemExit: 3"),
    "missing_dependency": ("import no_such_dependency_xyz\n", "ModuleNotFoundError"),
}


@pytest.fixture()
def plugins(tmp_path, monkeypatch):
    """Modules that fail in every way a plug-in can, on sys.path for this test."""
    for name, (body, _) in BROKEN.items():
        (tmp_path / f"hz_{name}.py").write_text(body)
    (tmp_path / "hz_ctors.py").write_text(textwrap.dedent("""
        import sys
        import numpy as np

        class Base:
            def reset(self, ctx): pass
            def act(self, obs): return np.zeros((obs.n_agents, 2))

        class RaisesInInit(Base):
            def __init__(self, **kw): raise RuntimeError("cannot open the serial port")

        class ExitsInInit(Base):
            def __init__(self, **kw): sys.exit("bye")

        class ExitsInAct(Base):
            def act(self, obs):
                if obs.t >= 2: sys.exit(0)
                return super().act(obs)

        class InterruptedInAct(Base):
            def act(self, obs):
                if obs.t >= 1: raise KeyboardInterrupt
                return super().act(obs)

        def not_a_class(**kw): raise AssertionError("called")
        NOT_CALLABLE = 3
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_a_module_that_fails_to_import_is_one_line(plugins, name, capsys, tmp_path):
    """Before: SyntaxError, a raising module body and sys.exit() were tracebacks (or an exit)."""
    with pytest.raises(ControllerLoadError, match=f"failed to load: importing hz_{name} raised") as ei:
        resolve_controller(f"hz_{name}:Thing")
    assert BROKEN[name][1] in str(ei.value) and "\n" not in str(ei.value)
    code = cli.main(["run", "static_density", "--controller", f"hz_{name}:Thing", "--out", str(tmp_path / "o"),
                     "--quiet", "--no-figures"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "failed to load" in err and "Traceback" not in err


@pytest.mark.parametrize("ref, what", [
    (":Lloyd", "is not a module:Class reference"), ("maacc_mj.controllers.lloyd:", "is not a module:Class reference"),
    ("  :  ", "is not a module:Class reference"), (".relative:Cls", "is not a module:Class reference"),
    ("a b:C", "is not a module:Class reference"), ("m:C:D", "is not a module:Class reference"),
    ("hz_ctors:Nope", "has no attribute 'Nope'"), ("no_such_module_xyz:C", "not found"),
    ("hz_ctors:not_a_class", "is not a class but function"), ("hz_ctors:NOT_CALLABLE", "is not a class"),
])
def test_bad_references_are_refused_before_anything_is_called(plugins, ref, what):
    with pytest.raises(ControllerNotFound, match=what):
        resolve_controller(ref)


def test_constructor_failures_are_load_failures(plugins, short):
    with pytest.raises(ControllerLoadError, match=r"'hz_ctors:RaisesInInit' failed to load: its constructor raised "
                                                  r"RuntimeError: cannot open the serial port"):
        run(short, "hz_ctors:RaisesInInit", progress=False)
    with pytest.raises(ControllerLoadError, match=r"constructor raised SystemExit: bye"):
        run(short, "hz_ctors:ExitsInInit", progress=False)
    with pytest.raises(ScenarioError, match="unknown parameter"):  # a bad parameter stays the scenario's problem
        run(short, "lloyd", params={"kq": 1.0}, progress=False)


def test_system_exit_in_act_is_reported_with_the_time(plugins, short, tmp_path, capsys):
    """Before: a plug-in's sys.exit(0) ended the program with status 0 and no results."""
    with pytest.raises(ControllerError, match=r"at t = 2\.000 s \(all agents\): act\(\) raised SystemExit\(0\)"):
        run(short, "hz_ctors:ExitsInAct", progress=False)
    code = cli.main(["run", "static_density", "--set", "sim.duration=4", "--controller", "hz_ctors:ExitsInAct",
                     "--out", str(tmp_path / "o"), "--quiet", "--no-figures"])
    assert code == 2 and "raised SystemExit(0)" in capsys.readouterr().err
    assert not (tmp_path / "o" / "summary.json").exists()


def test_keyboard_interrupt_in_act_is_an_interruption(plugins, short, tmp_path, capsys):
    with pytest.raises(KeyboardInterrupt):
        run(short, "hz_ctors:InterruptedInAct", out_dir=tmp_path / "api", progress=False)
    assert not (tmp_path / "api").exists()
    code = cli.main(["run", "static_density", "--set", "sim.duration=4", "--controller",
                     "hz_ctors:InterruptedInAct", "--out", str(tmp_path / "o"), "--quiet", "--no-figures"])
    assert code == 130 and "interrupted" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing half-written


# ------------------------------------------------------------------ the act() time limit


class Hangs(Recorder):
    """Hangs at t = 2 s: sleeping, or spinning in Python while swallowing every Exception."""

    def __init__(self, how: str):
        super().__init__()
        self.how = how

    def act(self, obs):
        if obs.t >= 2:
            if self.how == "sleep":
                time.sleep(30)
            else:
                t0 = time.monotonic()
                while time.monotonic() - t0 < 30:
                    try:
                        sum(range(1000))
                    except Exception:  # a careless plug-in cannot swallow the time limit
                        pass
        return super().act(obs)


@pytest.mark.parametrize("how", ["sleep", "spin"])
def test_act_time_limit_stops_a_hung_plugin(short, how):
    t0 = time.monotonic()
    with pytest.raises(ControllerError, match=r"at t = 2\.000 s .*did not return within its time limit of 0\.3 s"):
        run(short, Hangs(how), act_timeout=0.3, progress=False)
    assert time.monotonic() - t0 < 10


def test_act_time_limit_in_a_worker_thread(short):
    """Off the main thread there is no SIGALRM: a watchdog thread raises in the run's thread."""
    box: dict = {}

    def work():
        try:
            run(short, Hangs("spin"), act_timeout=0.3, progress=False)
        except BaseException as exc:  # noqa: BLE001 - the test inspects it
            box["exc"] = exc

    th = threading.Thread(target=work)
    th.start()
    th.join(15)
    assert not th.is_alive()
    assert isinstance(box.get("exc"), ControllerError) and "time limit" in str(box["exc"])


def test_act_time_limit_is_on_by_default_zero_is_off_and_checked(short, tmp_path, capsys):
    """Issue 23: a hung act() must not hang a run forever unattended: sim.act_timeout = 60 s by
    default (the option and the argument override it; 0 switches it off)."""
    import signal

    assert short.sim.act_timeout == 60.0
    base = run(short, Recorder(), progress=False)
    assert signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, signal.default_int_handler, None)
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    for limit in (5.0, 0.0):  # generous or off: same numbers
        r = run(short, Recorder(), act_timeout=limit, progress=False)
        np.testing.assert_array_equal(r.metrics["positions"], base.metrics["positions"])
    with pytest.raises(ControllerError, match="time limit of 0.3 s"):
        run(short.with_overrides({"sim.act_timeout": 0.3}), Hangs("spin"), progress=False)
    for bad in (-1.0, float("nan"), "5"):
        with pytest.raises(ScenarioError, match=r"act_timeout \(--act-timeout\)"):
            run(short, Recorder(), act_timeout=bad, progress=False)
    with pytest.raises(ScenarioError, match="sim.act_timeout: must be non-negative"):
        short.with_overrides({"sim.act_timeout": -1})
    code = cli.main(["run", "static_density", "--set", "sim.duration=2", "--act-timeout", "-1",
                     "--out", str(tmp_path / "o"), "--quiet", "--no-figures"])
    assert code == 2 and "--act-timeout" in capsys.readouterr().err


def test_default_act_time_limit_leaves_a_callers_alarm_alone(short):
    """The default limit borrows SIGALRM only when nobody else uses it (else a watchdog thread)."""
    import signal

    fired = []
    prev = signal.signal(signal.SIGALRM, lambda *a: fired.append(1))
    try:
        signal.setitimer(signal.ITIMER_REAL, 30.0)
        run(short, Recorder(), progress=False)
        assert signal.getitimer(signal.ITIMER_REAL)[0] > 0   # the caller's timer still runs
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, prev)
