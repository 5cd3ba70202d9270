"""The notebooks' exercises: an open cell for the student, a check that says whether the answer is right, and the
teacher's solutions kept apart, in :mod:`crt_core.report.teaching.exercise_solutions`.

Every notebook's parameters cell has ``solutions = False``. An exercise cell reads::

    my_count = None                                   # your answer: replace None
    if show_solutions(solutions):                     # the teacher's copy
        my_count = solve("01.test_instructions", test=test)
    check("01.test_instructions", my_count, expected=splits.manifest["counts"]["test"]["instructions"])

:func:`check` prints one line:

- ``Your turn: ...`` while the answer is still None (the executed copies of the main job show this, since the job
  runs with ``solutions = False``);
- ``Right: ...`` or ``Not yet: ...`` for a student's answer (a wrong answer never raises, so the notebook still runs
  to the end);
- ``Solution (teacher's copy): ...`` when the teacher's solution filled it; a wrong solution raises
  :class:`ExerciseError`, so the tests, which run the notebooks with ``$CRT_SOLUTIONS=1``, run every solution.

A teacher gets the solved notebooks with ``papermill -p solutions True`` or by setting ``CRT_SOLUTIONS=1`` before
starting Jupyter.
"""
from __future__ import annotations

import math
import os
from typing import Any

from crt_core.report.teaching.exercise_solutions import SOLUTIONS

SOLUTIONS_ENV = "CRT_SOLUTIONS"
YOUR_TURN, RIGHT, NOT_YET, SOLUTION = "Your turn:", "Right:", "Not yet:", "Solution (teacher's copy):"
VERDICT_PREFIXES = (YOUR_TURN, RIGHT, NOT_YET, SOLUTION)


class ExerciseError(AssertionError):
    """A teacher's solution that the exercise's own check rejects."""


def show_solutions(solutions: bool = False) -> bool:
    """Whether the teacher's solutions fill the exercises: the notebook's ``solutions`` parameter, or
    ``$CRT_SOLUTIONS=1`` (as ``make test`` sets it for nbval)."""
    return bool(solutions) or os.environ.get(SOLUTIONS_ENV, "") == "1"


def _matches(answer: Any, expected: Any, rel_tol: float) -> bool:
    if isinstance(expected, float) or isinstance(answer, float):
        try:
            return math.isclose(float(answer), float(expected), rel_tol=rel_tol, abs_tol=1e-12)
        except (TypeError, ValueError):
            return False
    if isinstance(expected, str) and isinstance(answer, str):
        return answer.strip().lower() == expected.strip().lower()
    return answer == expected


def check(name: str, answer: Any, expected: Any, *, what: str = "your answer", rel_tol: float = 1e-6,
          solved: bool | None = None) -> bool:
    """Print whether ``answer`` is ``expected`` (numbers to ``rel_tol``; words ignoring case) and return it.

    ``solved`` says the teacher's solution filled ``answer``; by default it is :func:`show_solutions`. A wrong
    solution raises :class:`ExerciseError`; a student's wrong answer only says "Not yet"."""
    solved = show_solutions() if solved is None else solved
    if answer is None:
        print(f"{YOUR_TURN} exercise {name}: replace None by {what}, then run this cell again.")
        return False
    right = _matches(answer, expected, rel_tol)
    if solved:
        if not right:
            raise ExerciseError(f"exercise {name}: the teacher's solution gives {answer!r}, the check expects "
                                f"{expected!r}")
        print(f"{SOLUTION} exercise {name}: {what} = {answer!r}, as the check expects.")
    elif right:
        print(f"{RIGHT} exercise {name}: {what} = {answer!r}.")
    else:
        print(f"{NOT_YET} exercise {name}: {what} = {answer!r}, the check expects something else; look again.")
    return right


def solve(name: str, **inputs: Any) -> Any:
    """The teacher's solution of exercise ``name`` (:data:`crt_core.report.teaching.exercise_solutions.SOLUTIONS`) on the
    notebook's objects ``inputs``."""
    if name not in SOLUTIONS:
        raise KeyError(f"no solution for exercise {name!r}; known: {', '.join(sorted(SOLUTIONS))}")
    return SOLUTIONS[name](**inputs)
