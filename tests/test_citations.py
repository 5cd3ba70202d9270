"""Equation citations use the paper's numbering (docs/design.md §1), and each equation is one cited function.

Kambara & Sugiura (2021) as printed: Λ and the CRB are unnumbered, ω_G is (3), the projections (4), ω_A (5),
ω (6), one head (7), multi-head (8), the FFN (9), the decoder (10)-(11), the generator (12) and the loss (13).
Earlier drafts of this repository cited "eq. 15" for the loss, "eq. 5-11" for box attention, "eq. 3" for Λ and
"eq. 4" for its embedding; none of those may come back. Citations of other papers (Xu et al.'s Show, Attend and
Tell) are allowed on lines that name that paper.
"""
from __future__ import annotations

import inspect
import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# A citation "eq. N", "eqs. N-M", "Eq. (N)", "equation N"; group 1 is the first number, group 2 an optional range end.
CITATION = re.compile(r"\b(?:eqs?|equations?)\.?\s*\(?(\d+)\)?(?:\s*[-–]\s*\(?(\d+)\)?)?", re.IGNORECASE)
OTHER_PAPER = re.compile(r"Xu|Show, Attend|arXiv 1502", re.IGNORECASE)
WRONG = [
    (re.compile(r"\beqs?\.?\s*\(?5\s*[-–]\s*11", re.I), "box attention is eqs. 3-9, not 5-11"),
    (re.compile(r"\beqs?\.?\s*\(?3\s*[-–]\s*4\b", re.I), "Λ is unnumbered and f_em is inside eq. (3)"),
    (re.compile(r"\beqs?\.?\s*\(?3\s*[-–]\s*11", re.I), "box attention is eqs. 3-9"),
    (re.compile(r"Λ(\(m, ?n\))?[^.\n()]{0,30}\(eq\.?\s*3\)", re.I), "Λ is unnumbered: cite (unnumbered, Λ)"),
    (re.compile(r"\beq\.?\s*\(?3\)?\s*:\s*(the\s+)?(pairwise\s+)?displacement", re.I), "Λ is unnumbered"),
    (re.compile(r"embedding[^.\n]{0,25}\(eq\.?\s*4\)|\beq\.?\s*\(?4\)?\s*[:,]?\s*(Emb|the sinusoidal)", re.I),
     "the embedding f_em is part of eq. (3); eq. (4) is the projections"),
]


def _texts() -> list[tuple[str, str]]:
    """(name, text) of every package module, notebook source cell, the README and every regenerated table."""
    out = [(str(p.relative_to(REPO)), p.read_text()) for p in sorted((REPO / "crt_core").rglob("*.py"))]
    for nb in sorted((REPO / "notebooks").glob("*.ipynb")):
        for i, cell in enumerate(json.loads(nb.read_text())["cells"]):
            out.append((f"{nb.relative_to(REPO)} cell {i}", "".join(cell["source"])))
    out.append(("README.md", (REPO / "README.md").read_text()))
    for table in sorted((REPO / "paper_tables").rglob("*")):
        if table.suffix in (".md", ".tex"):
            out.append((str(table.relative_to(REPO)), table.read_text()))
    return out


def _lines(text: str):
    for n, line in enumerate(text.splitlines(), 1):
        if not OTHER_PAPER.search(line):
            yield n, line


def test_no_old_wrong_citation_comes_back():
    bad = [f"{name}:{n}: {why}: {line.strip()[:100]}"
           for name, text in _texts() for n, line in _lines(text) for rx, why in WRONG if rx.search(line)]
    assert not bad, "\n".join(bad)


def test_every_citation_is_a_number_the_paper_has():
    """The paper numbers its displayed equations 1-13; a larger number cannot be a citation of it."""
    bad = []
    for name, text in _texts():
        for n, line in _lines(text):
            for m in CITATION.finditer(line):
                nums = [int(g) for g in m.groups() if g]
                if any(k < 1 or k > 13 for k in nums):
                    bad.append(f"{name}:{n}: {m.group(0)!r} in {line.strip()[:100]}")
    assert not bad, "\n".join(bad)


def test_the_detector_catches_the_old_forms():
    """The checks above can fail: each old form is caught."""
    for old in ("the loss (eq. 15)", "box MHA (eq. 5-11)", "Λ (eq. 3)", "(eq. 3-4)", "Eq. 3: the pairwise displacement",
                "its sinusoidal embedding (eq. 4)"):
        caught = any(rx.search(old) for rx, _ in WRONG) or any(
            int(g) > 13 for m in CITATION.finditer(old) for g in m.groups() if g)
        assert caught, old


def _equation_functions():
    from crt_core import geometry
    from crt_core.models import attention, crt
    from crt_core.training import objective

    return [
        (geometry.displacement, "(unnumbered, Λ)"),
        (crt.CaseRelationBlock, "(unnumbered, CRB)"),
        (attention.geometric_weights, "Eq. (3)"),
        (geometry.sinusoidal_embedding, "eq. 3"),
        (attention.BoxMultiHeadAttention.project, "Eq. (4)"),
        (attention.visual_logits, "Eq. (5)"),
        (attention.box_attention_weights, "Eq. (6)"),
        (attention.head_output, "Eq. (7)"),
        (attention.merge_heads, "eq. (8)"),
        (attention.FeedForward, "Eq. (9)"),
        (crt.DecoderLayer, "Eqs. (10)-(11)"),
        (crt.CRTModel.generate, "Eq. (12)"),
        (objective.caption_loss, "Eq. (13)"),
    ]


@pytest.mark.parametrize("index", range(13))
def test_each_equation_is_one_function_citing_it(index):
    fn, cite = _equation_functions()[index]
    doc = inspect.getdoc(fn) or ""
    assert cite in doc, f"{fn.__qualname__}'s docstring does not cite {cite}: {doc[:120]!r}"
