"""Every error type of the package crosses a process boundary intact (pickle), so a failing run
on a pool or a Ray worker comes back as itself, not as a broken pool."""
from __future__ import annotations

import importlib
import inspect
import pickle
import pkgutil

import pytest

import maacc_mj

# one sample construction per error class the package defines; a new error class without an
# entry here fails test_every_error_class_is_listed, so its pickling gets tested too
SAMPLES = {
    "ControllerError": lambda c: c("lloyd", 12.5, "returned NaN", agent=3),
    "ControllerNotFound": lambda c: c("controller 'x' is not registered"),
    "ScenarioError": lambda c: c("harbour.toml", "sim.duration", "must be positive, got -1.0"),
    "LearningError": lambda c: c("not stabilizable"),
    "RenderUnavailable": lambda c: c("no off-screen OpenGL back-end"),
    "RunError": lambda c: c("harbour.toml", "lloyd", 4.0, "agents 1 and 2 coincide", agents=(1, 2)),
    "OutputError": lambda c: c("runs/x", "exists and is not a folder"),
    "ContainmentError": lambda c: c("harbour.toml", "lloyd", 7.25, 3, [4.1, -0.2], 0.2, speed_bound=4.0),
    "PhysicsError": lambda c: c("harbour.toml", "tvd_c", 1.5, "mjWARN_BADQACC", "NaN in qacc", agent=0),
    "ActTimeout": lambda c: c(0.5),
    "RunTimeout": lambda c: c("harbour.toml", "lloyd", 2.5, 3.0),
    "WorkerLost": lambda c: c("the worker process died", node="n1", host="h", pid=12),
    "LandError": lambda c: c("obstacle 'pier'", "overlaps obstacle 'hull' at [1.2, 0.4]"),
}
#: classes that keep the built-in exception constructor (one message) need no entry
_ONE_MESSAGE = lambda c: c("a message")  # noqa: E731


def _error_classes() -> dict[str, type]:
    found: dict[str, type] = {}
    for info in pkgutil.walk_packages(maacc_mj.__path__, "maacc_mj."):
        try:
            mod = importlib.import_module(info.name)
        except ImportError:  # an optional extra that is not installed
            continue
        for name, obj in vars(mod).items():
            if (inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == mod.__name__):
                found[f"{obj.__module__}.{name}"] = obj
    return found


def _own_init(cls: type) -> bool:
    return any("__init__" in vars(k) for k in cls.__mro__ if k.__module__.startswith("maacc_mj"))


def test_every_error_class_is_listed():
    missing = sorted(k for k, c in _error_classes().items() if _own_init(c) and c.__name__ not in SAMPLES)
    assert not missing, f"add a sample construction for {missing} to SAMPLES"


@pytest.mark.parametrize("qualname", sorted(_error_classes()))
def test_error_pickles_intact(qualname):
    cls = _error_classes()[qualname]
    err = SAMPLES.get(cls.__name__, _ONE_MESSAGE)(cls)
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is cls
    assert str(back) == str(err) and back.args == err.args
    assert vars(back) == vars(err)  # controller, t, agent, source, key, reason, ...


def test_controller_error_keeps_its_context():
    from maacc_mj.controllers.base import ControllerError

    e = pickle.loads(pickle.dumps(ControllerError("tvd_c", 3.0, "act() raised ValueError: x", agent=2)))
    assert (e.controller, e.t, e.agent) == ("tvd_c", 3.0, 2)
    assert "agent 2" in str(e) and "t = 3.000 s" in str(e)


def test_errors_come_back_from_a_spawned_process():
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from maacc_mj.controllers.base import ControllerError

    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        fut = pool.submit(_raise_controller_error)
        with pytest.raises(ControllerError, match="agent 1") as e:
            fut.result(timeout=120)
    assert e.value.t == 2.0


def _raise_controller_error():
    from maacc_mj.controllers.base import ControllerError

    raise ControllerError("lloyd", 2.0, "returned a wrong shape", agent=1)


def test_a_scenario_error_with_many_problems_keeps_them_all():
    from maacc_mj.schema import ScenarioError

    err = ScenarioError.combine([ScenarioError("a.toml", "sim.duration", "must be positive"),
                                 ScenarioError("a.toml", "agents.positions", "is required")])
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == str(err)
    assert [(e.source, e.key, e.reason) for e in back.errors] == [(e.source, e.key, e.reason) for e in err.errors]
