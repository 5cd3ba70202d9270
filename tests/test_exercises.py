"""Exercises arrive open (crt_core.report.teaching.exercises): each exercise cell of a notebook source starts from ``None``,
fills it only from the teacher's solutions, and ends on ``check``; every solution it names exists; the check says
"Your turn" / "Right" / "Not yet" and raises only on a wrong teacher's solution. An executed copy of the main job
shows no exercise solved unless its output says it is the teacher's copy."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from crt_core.report.teaching import exercises
from crt_core.report.teaching.exercise_solutions import SOLUTIONS
from crt_core.report.teaching.exercises import ExerciseError, check, show_solutions, solve

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("[0-9][0-9]_*.ipynb"))
EXECUTED = REPO / "results" / "notebooks"
CHECK_CALL = re.compile(r'\bcheck\(\s*"([0-9]{2}\.[a-z0-9_]+)"')


def _code_cells(path: Path) -> list[str]:
    return ["".join(c["source"]) for c in json.loads(path.read_text())["cells"] if c["cell_type"] == "code"]


def exercise_cells(path: Path) -> list[tuple[int, str]]:
    """(index among code cells, source) of each cell that checks an exercise."""
    return [(i, s) for i, s in enumerate(_code_cells(path)) if CHECK_CALL.search(s)]


def solved_exercise_outputs(nb: dict) -> list[str]:
    """The outputs of an executed notebook's exercise checks that show an answer without saying it is the
    teacher's solution (a "Right"/"Not yet" line means someone typed an answer into the copy)."""
    bad = []
    for cell in nb["cells"]:
        if cell["cell_type"] != "code" or not CHECK_CALL.search("".join(cell["source"])):
            continue
        text = "".join(str(o.get("text", "")) for o in cell.get("outputs", []) if o.get("output_type") == "stream")
        lines = [ln for ln in text.splitlines() if ln.startswith(exercises.VERDICT_PREFIXES)]
        if not lines:
            bad.append(f"{CHECK_CALL.search(''.join(cell['source'])).group(1)}: no check line in the output")
        bad += [ln for ln in lines if not ln.startswith((exercises.YOUR_TURN, exercises.SOLUTION))]
    return bad


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_exercise_starts_open_and_is_filled_only_by_the_solutions(path):
    params = next("".join(c["source"]) for c in json.loads(path.read_text())["cells"]
                  if "parameters" in c.get("metadata", {}).get("tags", []))
    cells = exercise_cells(path)
    if cells:
        assert re.search(r"^solutions = False\b", params, re.M), f"{path.name}: parameters need solutions = False"
    for i, src in cells:
        name = CHECK_CALL.search(src).group(1)
        assert name.startswith(path.name[:2] + "."), f"{path.name} code cell {i}: {name} names another notebook"
        assert name in SOLUTIONS, f"{path.name} code cell {i}: no solution {name} in exercise_solutions"
        assigned = re.findall(r"^(my_\w+)\s*=\s*(.+)$", src, re.M)
        assert assigned, f"{path.name} code cell {i}: the student's answer is a my_... variable"
        for var, value in assigned:
            assert value.split("#")[0].strip() == "None", \
                f"{path.name} code cell {i}: {var} arrives as {value.strip()!r}, not None (an exercise ships open)"
        assert "show_solutions(solutions)" in src and f'solve("{name}"' in src, \
            f"{path.name} code cell {i}: fill the answer only under show_solutions(solutions) from solve()"
    checked = {i for i, _ in cells}
    loose = [i for i, src in enumerate(_code_cells(path)) if i not in checked and re.search(r"^my_\w+\s*=", src, re.M)]
    assert not loose, f"{path.name} code cells {loose}: an answer (my_...) outside an exercise check"


def test_check_says_your_turn_right_not_yet_and_refuses_a_wrong_solution(capsys):
    assert check("01.x", None, 3, solved=False) is False
    assert capsys.readouterr().out.startswith(exercises.YOUR_TURN)
    assert check("01.x", 3, 3, solved=False) is True
    assert capsys.readouterr().out.startswith(exercises.RIGHT)
    assert check("01.x", 4, 3, solved=False) is False
    assert capsys.readouterr().out.startswith(exercises.NOT_YET)
    assert check("01.x", 0.1 + 0.2, 0.3, solved=True) is True
    assert capsys.readouterr().out.startswith(exercises.SOLUTION)
    assert check("01.x", " Down", "down", solved=False) is True
    with pytest.raises(ExerciseError, match="01.x"):
        check("01.x", 4, 3, solved=True)


def test_solutions_are_shown_by_the_parameter_or_the_environment(monkeypatch):
    monkeypatch.delenv(exercises.SOLUTIONS_ENV, raising=False)
    assert not show_solutions(False) and show_solutions(True)
    monkeypatch.setenv(exercises.SOLUTIONS_ENV, "1")
    assert show_solutions(False)


def test_solve_names_the_known_exercises_for_an_unknown_one():
    with pytest.raises(KeyError, match="01.test_instructions"):
        solve("01.no_such_exercise")


def test_a_typed_answer_in_an_executed_copy_is_caught():
    cell = {"cell_type": "code", "source": ['check("01.x", my_count, expected=3)'],
            "outputs": [{"output_type": "stream", "text": "Right: exercise 01.x: my_count = 3.\n"}]}
    assert solved_exercise_outputs({"cells": [cell]}) == ["Right: exercise 01.x: my_count = 3."]
    cell["outputs"][0]["text"] = "Your turn: exercise 01.x: replace None by my_count, then run this cell again.\n"
    assert solved_exercise_outputs({"cells": [cell]}) == []


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_the_committed_executed_copy_shows_no_solved_exercise(path):
    executed = EXECUTED / path.name
    if not executed.exists():
        pytest.skip(f"{executed.relative_to(REPO)} not committed")
    nb = json.loads(executed.read_text())
    params = nb.get("metadata", {}).get("papermill", {}).get("parameters", {})
    source_has_exercises = bool(exercise_cells(path))
    if source_has_exercises and "solutions" not in "".join("".join(c["source"]) for c in nb["cells"]):
        pytest.xfail(f"{executed.relative_to(REPO)} was executed before the exercises opened "
                     f"(parameters {params}); the next clean make paper regenerates it")
    assert solved_exercise_outputs(nb) == [], f"{executed.relative_to(REPO)}: solved exercises shown"


def test_the_paired_t_solution_is_scipys_statistic():
    import pandas as pd
    from scipy import stats

    wide = pd.DataFrame({"train": [50.0, 52.5, 49.0, 51.0], "aug": [53.0, 52.0, 51.5, 55.0]})
    assert math.isclose(SOLUTIONS["07.paired_t"](wide=wide, arm="aug", base="train"),
                        float(stats.ttest_rel(wide["aug"], wide["train"]).statistic), rel_tol=1e-12)
