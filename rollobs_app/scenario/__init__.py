"""Scenarios: the schema and its checks (``schema``), TOML in and out (``toml``),
building the core's ``Problem`` (``build``), the bundled files (``library``) and
running them through the core's one loop (``runs``). The names below are the
layer's face; modules inside it import each other directly, never this one."""

from ..errors import ScenarioError
from .build import SHARED_KEYS, problem_batch
from .library import SCENARIO_DIR, bundled, describe, resolve
from .modelfiles import command_line_scenario, load_model
from .runs import (
    NOT_ON_A_LOG,
    Variation,
    apply_variation,
    check_events,
    estimate_log,
    members,
    observers,
    simulate_batch,
    simulate_scenario,
    steering_rates,
    unused_on_a_log,
    warm_engine,
)
from .schema import RESTART_SECTIONS, Scenario, default, from_dict, to_dict
from .toml import dumps_toml, load, loads

__all__ = [
    "NOT_ON_A_LOG",
    "RESTART_SECTIONS",
    "SCENARIO_DIR",
    "SHARED_KEYS",
    "Scenario",
    "ScenarioError",
    "Variation",
    "apply_variation",
    "bundled",
    "check_events",
    "command_line_scenario",
    "describe",
    "default",
    "dumps_toml",
    "estimate_log",
    "from_dict",
    "load",
    "load_model",
    "loads",
    "members",
    "observers",
    "problem_batch",
    "resolve",
    "simulate_batch",
    "simulate_scenario",
    "steering_rates",
    "to_dict",
    "unused_on_a_log",
    "warm_engine",
]
