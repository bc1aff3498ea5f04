"""step() allocates nothing that survives the tick (tracemalloc over 100k ticks)."""

import math
import tracemalloc
from pathlib import Path

import pytest

import ppc_embedded

PACKAGE = str(Path(ppc_embedded.__file__).parent)


def run(controller, ticks, t0=0.0):
    step = controller.step
    for k in range(ticks):
        t = t0 + k * 1e-3
        step(t, 4.0 + 0.3 * math.sin(t), 4.0 - 0.2 * math.sin(t), 0.5 * math.cos(t))


def ppc_bytes(snapshot) -> int:
    return sum(
        s.size
        for s in snapshot.statistics("filename")
        if s.traceback[0].filename.startswith(PACKAGE)
    )


@pytest.mark.parametrize(
    ("architecture", "mode", "headway"),
    [
        ("pf", "dynamic", 0.0),
        ("pf", "kinematic", 0.0),
        ("bd", "dynamic", 0.0),
        ("bd", "kinematic", 0.0),
        ("pf", "dynamic", 0.03),  # constant time-headway spacing (platoon.headway)
    ],
)
def test_no_net_allocation_over_100k_ticks(paper_bd, architecture, mode, headway):
    config = paper_bd.replace(architecture=architecture, mode=mode, headway=headway)
    controller = config.controller(1)
    run(controller, 1000)  # warm up
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        run(controller, 100_000, t0=1.0)
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    grown = ppc_bytes(after) - ppc_bytes(before)
    assert grown <= 0, f"{grown} bytes retained by ppc_embedded after 100k ticks"


def test_slots_no_instance_dict(paper_pf):
    controller = paper_pf.controller(1)
    assert not hasattr(controller, "__dict__")
    with pytest.raises(AttributeError):
        controller.new_attribute = 1


def test_tracemalloc_would_see_a_leak(paper_pf):
    """The measurement itself works: a per-tick list kept alive shows up as growth."""
    kept = []
    controller = paper_pf.controller(1)
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        for k in range(1000):
            kept.append([controller.step(k * 1e-3, 4.0, None, 0.0)])
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    here = sum(s.size for s in after.statistics("filename") if s.traceback[0].filename == __file__)
    here -= sum(
        s.size for s in before.statistics("filename") if s.traceback[0].filename == __file__
    )
    assert here > 1000 * 56


def test_traced_growth_sees_what_the_package_keeps(paper_pf):
    """conftest.traced_growth counts objects allocated by ppc_embedded's code and kept."""
    from tests.conftest import traced_growth

    kept = []
    build = lambda: [paper_pf.controller(1) for _ in range(10)]  # noqa: E731
    assert traced_growth(lambda: kept.extend(build()), warm=build) > 1000
    assert traced_growth(build, warm=build) <= 0  # built and dropped: nothing kept


BUILD_OPS = {
    "BUILD_LIST",
    "BUILD_TUPLE",
    "BUILD_MAP",
    "BUILD_SET",
    "BUILD_CONST_KEY_MAP",
    "LIST_APPEND",
    "SET_ADD",
    "MAP_ADD",
    "LIST_EXTEND",
    "DICT_UPDATE",
    "BUILD_SLICE",
}


def hot_path_functions():
    """``step``, ``cooperate``, every method of every per-vehicle stage (the ``...Array`` twins
    are the simulator's) but set-up, and the law functions they call."""
    import inspect

    from ppc_embedded import law, stages
    from ppc_embedded.controller import VehicleController
    from ppc_embedded.stages import degraded, funnels, inputs, limiter, v2v

    functions = [VehicleController.step, VehicleController.cooperate, degraded.degraded_transition]
    for module in (degraded, funnels, inputs, limiter, v2v):
        for name, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ != module.__name__ or name.endswith("Array"):
                continue
            functions += [
                f
                for key, f in vars(cls).items()
                if inspect.isfunction(f) and key not in ("__init__", "reset")
            ]
    functions += [law.performance, law.funnel_term, law.integrated, law.low_pass]
    functions += [law.extrapolated_speed, law.cooperative_feedforward, law.spacing_error]
    assert stages.__doc__ and len(functions) > 15
    return functions


def test_hot_path_bytecode_builds_no_containers():
    """CPython's freelists hide short-lived tuples from tracemalloc, so check the bytecode too."""
    import dis

    for function in hot_path_functions():
        ops = {ins.opname for ins in dis.get_instructions(function)}
        assert not ops & BUILD_OPS, f"{function.__qualname__} builds containers: {ops & BUILD_OPS}"
        called = {
            ins.argval
            for ins in dis.get_instructions(function)
            if ins.opname in ("LOAD_GLOBAL", "LOAD_METHOD", "LOAD_ATTR")
        }
        assert not called & {"list", "dict", "tuple", "set", "Status"}, (
            function.__qualname__,
            called,
        )
