"""Instruction rewriting without a language model."""

from __future__ import annotations

import pytest

from rebot_lerobot.synth.instruction import rewrite_instruction

CASES = [
    ("put the yellow mug on the table", "spoon", "towel", "put the spoon on the towel"),
    ("Put the blue block in the green bowl", "carrot", None, "Put the carrot in the green bowl"),
    ("Place the mushroom in front of the microwave", "spoon", "plate", "Place the spoon in front of the plate"),
    ("move the toy and put it in the vessel", "apple", "sink", "move the apple and put it in the sink"),
    (
        "Pick up the longer upright white container from the table and put it in the orange plastic bag",
        "coke can",
        "plate",
        "Pick up the coke can from the table and put it in the plate",
    ),
    ("pick up the carrot", "green cube", None, "pick up the green cube"),
    ("pick up carrot", "spoon", "towel", "pick up the spoon and put it on the towel"),
]


@pytest.mark.parametrize(("original", "obj", "container", "expected"), CASES)
def test_phrases_are_replaced(original: str, obj: str, container: str | None, expected: str) -> None:
    result = rewrite_instruction(original, obj, container)
    assert result.text == expected and not result.used_template


def test_original_phrases_are_reported() -> None:
    result = rewrite_instruction("put the yellow mug on the table", "spoon", "towel")
    assert (result.object_phrase, result.container_phrase) == ("yellow mug", "table")


@pytest.mark.parametrize("original", ["", "   ", "wipe down everything", "robot_trajectory_prediction"])
def test_template_when_no_phrase_is_found(original: str) -> None:
    result = rewrite_instruction(original, "spoon", "towel")
    assert result.used_template and result.text == "put the spoon on the towel"
    assert rewrite_instruction(original, "spoon").text == "pick up the spoon"
