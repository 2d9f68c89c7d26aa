"""The children's settings: a frozen dataclass that survives the pickling of a fork-server start."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import pytest

from spacearm.rt.checks import RtConfig, check_watchdog, plan_run
from spacearm.rt.children import ChildConfig
from spacearm.rt.executive import child_config

ROOT = Path(__file__).resolve().parents[2]


class _Names:
    """The two segment names :func:`child_config` reads (no shared memory is created)."""

    bus_name = "spacearm-test-bus"
    stats_name = "spacearm-test-stats"


@pytest.mark.parametrize("lockstep", [False, True])
def test_child_config_is_frozen_and_pickles(lockstep):
    cfg = RtConfig(scenario_path=str(ROOT / "scenarios" / "paper-example1.toml"),
                   rate_hz=100.0, duration_s=0.5, lockstep=lockstep)
    plan = plan_run(cfg, None)
    cfg = check_watchdog(cfg, plan.scen)
    place = {"cpu": 1, "others": {0}, "why": "a test's CPU"}
    cc = child_config(cfg, plan, _Names(), None, place)
    assert isinstance(cc, ChildConfig)
    back = pickle.loads(pickle.dumps(cc))
    assert back == cc and type(back.layout) is type(cc.layout)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cc.n_ticks = 1  # type: ignore[misc]
    # what the children read, from the plan and the settings
    assert cc.ticks_per_period * 100.0 == pytest.approx(1.0 / plan.timing.servo_dt)
    assert cc.n_ticks == plan.n_ticks and cc.periods == -(-cc.n_ticks // cc.ticks_per_period)
    assert cc.period_ns == 10_000_000 and cc.spin_ns <= cc.period_ns // 10
    assert cc.warmup == (0 if lockstep else cfg.warmup)
    assert (cc.cpu, cc.cpu_why) == (1, "a test's CPU")
    assert cc.stall_misses == plan.scen.simulation.stall_misses
    assert cc.layout == plan.layout and cc.bus_name == "spacearm-test-bus"
    # the monitor's copy: the same settings but for the servo period
    mon = dataclasses.replace(cc, servo_dt=0.002)
    assert mon.servo_dt == 0.002 and dataclasses.replace(mon, servo_dt=cc.servo_dt) == cc
