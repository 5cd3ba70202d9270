"""The teacher's solutions to the notebooks' exercises (:mod:`crt_core.report.exercises`), one function each.

Each takes the notebook's own objects by keyword and returns the answer the exercise asks for. The notebooks call
them only when solutions are shown (``solutions = True``, or ``$CRT_SOLUTIONS=1`` as the tests run them), so the
executed copies of the main job leave every exercise open. The key is ``"<notebook number>.<short name>"``.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any


def test_instructions(test: Iterable[Any]) -> int:
    """01: the test split's instructions, counted from its scenes (each object carries several)."""
    return sum(len(obj.instructions) for scene in test for obj in scene.objects)


SOLUTIONS: dict[str, Callable[..., Any]] = {
    "01.test_instructions": test_instructions,
}
