"""The paper's published numbers, each cited to where Kambara & Sugiura (2021, RA-L 6(4), arXiv:2107.00789) print
it: Table I and Section V-B (the settings), Table II (the methods), Table III (the ablations), Section V-C (the
mean opinion score) and Section V-D (the error analysis). Every table and the claims table read them from here;
nothing else types them."""
from __future__ import annotations

# Table I (hyperparameters) and Section V-B (experimental settings): the optimiser, learning rate, batch size,
# epochs, layers, heads and parameter count are Table I's; d_model 512 is implied there, not printed; the epochs of the
# baselines and the visual features are Section V-B's.
PAPER_TABLE_I: dict[str, str] = {
    "optimiser": "Adam (β1 = 0.9, β2 = 0.999)", "learning rate": "5e-4", "batch size": "15",
    "epochs (CRT)": "10", "epochs (ORT / SAT / ABEN)": "20 / 20 / 30", "encoder layers": "6",
    "decoder layers": "6", "attention heads": "8", "d_model": "512 (implied)", "trainable parameters (CRT)": "59M",
    "context regions N": "30", "visual feature": "ResNet-50 conv5 (2048-d); Up-Down for context",
}
# Section V-B and the captions of Tables II and III: each number is the mean ± std of 5 runs. The claims table's
# Welch test of the paper's own numbers (crt_core.evaluation.welch) uses this count and reads each std as a sample
# std.
PAPER_RUNS = 5
# Table II (comparison with the baselines, PFN-PIC test set): mean ± std of 5 runs, ×100.
PAPER_TABLE_II: dict[str, dict[str, tuple[float, float]]] = {
    "sat": {"BLEU4": (9.6, 0.5), "ROUGE-L": (36.1, 0.5), "METEOR": (17.2, 0.3), "CIDEr-D": (15.4, 0.7),
            "SPICE": (9.4, 0.6)},
    "aben": {"BLEU4": (15.2, 0.8), "ROUGE-L": (46.8, 1.0), "METEOR": (21.2, 0.8), "CIDEr-D": (18.2, 1.8),
             "SPICE": (23.4, 2.1)},
    "ort": {"BLEU4": (8.0, 1.2), "ROUGE-L": (39.4, 0.7), "METEOR": (17.3, 0.7), "CIDEr-D": (27.9, 2.8),
            "SPICE": (26.4, 1.3)},
    "crt": {"BLEU4": (14.9, 1.1), "ROUGE-L": (49.7, 1.0), "METEOR": (23.1, 0.7), "CIDEr-D": (96.6, 12.0),
            "SPICE": (44.0, 2.3)},
}
# Table III (ablation of the CRB's input streams (X_cont, x_dest, x_targ)): mean ± std of 5 runs, ×100.
PAPER_TABLE_III: dict[str, dict[str, tuple[float, float]]] = {
    "a": {"BLEU4": (7.1, 1.8), "ROUGE-L": (39.6, 0.6), "METEOR": (16.5, 1.0), "CIDEr-D": (27.6, 2.3),
          "SPICE": (27.3, 2.2)},
    "b": {"BLEU4": (12.6, 4.6), "ROUGE-L": (42.7, 4.7), "METEOR": (19.7, 2.5), "CIDEr-D": (34.0, 5.5),
          "SPICE": (29.5, 6.4)},
    "c": {"BLEU4": (9.5, 0.7), "ROUGE-L": (43.9, 0.7), "METEOR": (19.3, 0.5), "CIDEr-D": (74.6, 4.9),
          "SPICE": (33.4, 1.1)},
    "d": {"BLEU4": (13.3, 1.0), "ROUGE-L": (44.0, 0.5), "METEOR": (20.4, 0.4), "CIDEr-D": (37.0, 2.8),
          "SPICE": (33.0, 0.8)},
    "e": {"BLEU4": (10.3, 0.6), "ROUGE-L": (44.6, 1.1), "METEOR": (19.7, 0.7), "CIDEr-D": (81.8, 7.0),
          "SPICE": (34.5, 2.5)},
    "f": {"BLEU4": (14.9, 1.0), "ROUGE-L": (49.3, 1.1), "METEOR": (23.0, 0.5), "CIDEr-D": (92.1, 6.1),
          "SPICE": (42.5, 2.5)},
    "g": {"BLEU4": (14.9, 1.1), "ROUGE-L": (49.7, 1.0), "METEOR": (23.1, 0.7), "CIDEr-D": (96.6, 12.0),
          "SPICE": (44.0, 2.3)},
}
PAPER_TABLE_III_SPICE: dict[str, tuple[float, float]] = {c: row["SPICE"] for c, row in PAPER_TABLE_III.items()}
# Section V-C (subjective evaluation): 5 subjects rated the intelligibility (1-5) of the reference, ABEN and CRT
# sentences of 50 random test images; mean ± std, and the p-value of its CRT-vs-ABEN test.
PAPER_MOS: dict[str, tuple[float, float]] = {"reference": (3.8, 1.2), "aben": (1.2, 0.4), "crt": (2.6, 1.5)}
PAPER_MOS_P = 8.8e-35
# Section V-D (error analysis): 100 random CRT outputs, each error put in one category by its main cause.
PAPER_ERRORS: dict[str, int] = {"STE": 22, "MTE": 12, "DE": 0, "SE": 7, "O": 2}
PAPER_ERROR_TOTALS = {"errors": 43, "samples with errors": 42, "samples": 100}


def paper_errors_sentence() -> str:
    """The paper's error analysis in one sentence, from :data:`PAPER_ERRORS` and :data:`PAPER_ERROR_TOTALS`."""
    t = PAPER_ERROR_TOTALS
    return (f"The paper found {t['errors']} errors in {t['samples with errors']} of {t['samples']} samples: "
            + ", ".join(f"{k} {v}" for k, v in PAPER_ERRORS.items()) + ".")


def paper_mos_sentence() -> str:
    """The paper's MOS in one sentence, from :data:`PAPER_MOS` and :data:`PAPER_MOS_P`."""
    names = {"reference": "reference", "aben": "ABEN", "crt": "CRT"}
    return ("The paper reports MOS " + ", ".join(f"{names[k]} {m} ± {s}" for k, (m, s) in PAPER_MOS.items())
            + f" and p = {PAPER_MOS_P:.1e} for CRT vs ABEN.")
