"""Built-in scenarios: five driving corner cases with positive and neutral prompts."""

from __future__ import annotations

import pytest

from c4l.ml.vlm.prompts import BUILTIN_SCENARIOS, CONDITION_PROMPTS, ScenarioPrompts


def test_builtins_are_the_five_scenarios_with_threshold_one_half() -> None:
    assert set(BUILTIN_SCENARIOS) == {"fog", "light_pollution", "rain", "snow", "night"}
    for name, scenario in BUILTIN_SCENARIOS.items():
        assert scenario.name == name and scenario.threshold == 0.5
        assert scenario.positive and scenario.neutral


def test_neutrals_are_clear_plus_every_other_condition_and_never_the_target() -> None:
    clear = "a photo of a road on a clear day"
    for name, scenario in BUILTIN_SCENARIOS.items():
        assert clear in scenario.neutral
        assert not set(scenario.positive) & set(scenario.neutral)
        others = {c for c in CONDITION_PROMPTS if c != name}
        assert set(scenario.neutral) == {CONDITION_PROMPTS[c][0] for c in others}


def test_scenario_round_trips_through_a_dict() -> None:
    scenario = BUILTIN_SCENARIOS["fog"]
    assert ScenarioPrompts.from_dict(scenario.to_dict()) == scenario


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"positive": ()}, "positive"),
        ({"neutral": ()}, "neutral"),
        ({"neutral": ("  ",)}, "neutral"),
        ({"threshold": 1.5}, "threshold"),
        ({"threshold": float("nan")}, "threshold"),
    ],
)
def test_invalid_scenarios_are_rejected(kwargs: dict, message: str) -> None:
    base = {"name": "glare", "positive": ("sun glare",), "neutral": ("a clear road",)}
    with pytest.raises(ValueError, match=message):
        ScenarioPrompts(**{**base, **kwargs})
