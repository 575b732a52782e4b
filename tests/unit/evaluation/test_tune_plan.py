"""`scripts/tune_plan.py`'s configurations: the policy's settings and the core's chain_k."""

from __future__ import annotations

import importlib.util

import pytest

from kg_schema.paths import PROJECT_ROOT
from services.planner.policies.kg_config import KgPolicyConfig


def _script():
    spec = importlib.util.spec_from_file_location("tune_plan", PROJECT_ROOT / "scripts" / "tune_plan.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_configuration_takes_policy_settings_and_the_cores_chain_k() -> None:
    tune = _script()
    assert tune.parse_config("") == {}
    config = tune.parse_config("goal_k=3,chain_k=40,chain_weight=0.1,scene_share=0.5")
    assert config == {"goal_k": 3, "chain_k": 40, "chain_weight": 0.1, "scene_share": 0.5}
    assert isinstance(config["chain_k"], int)
    assert "chain_k" in tune.CORE_INTS and "chain_k" not in tune.INTS  # not a KgPolicy argument


def test_a_boolean_setting_takes_0_or_1() -> None:
    tune = _script()
    assert tune.parse_config("source_every_fetch=1") == {"source_every_fetch": True}
    assert tune.parse_config("source_every_fetch=0,goal_k=0") == {"source_every_fetch": False, "goal_k": 0}
    with pytest.raises(SystemExit, match="0 or 1"):
        tune.parse_config("source_every_fetch=yes")


def test_an_unknown_setting_names_the_known_ones() -> None:
    with pytest.raises(SystemExit, match="chain_k"):
        _script().parse_config("chain_size=3")


def test_the_settings_the_script_takes_are_the_kg_policys_configuration() -> None:
    tune = _script()
    assert set(KgPolicyConfig.model_fields) >= tune.FLOATS | tune.INTS | tune.BOOLS | tune.CORE_INTS


@pytest.mark.parametrize("text", ["chain_k=51", "chain_k=-1"])
def test_chain_k_beyond_what_kg_api_serves_is_refused(text: str) -> None:
    with pytest.raises(SystemExit, match="chain_k must be 0-50"):
        _script().parse_config(text)
