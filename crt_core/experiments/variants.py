"""Named CRT variants: this repository's extensions, each a set of ``ModelConfig`` fields over the faithful CRT
(by their paths under ``model``, as ``--set`` names them: ``crt.relations``), run as their own rows beside it
(never changing the faithful default).

A grid run of a variant is ``RunSpec("crt", condition, seed, variant)``, condition (g) unless the variant is
trained under an ablation too (:func:`main_job_conditions`); its run id is
``<profile>_crt-<variant>_<condition>_s<seed>`` and its results load with method ``crt-<variant>`` and that
condition (:func:`variant_method`), so every table keyed by method and condition gives it its own row.

- ``signed``: the signed displacement (δx, δy keep their sign, embedded as the paper embeds Λ), so a region left
  of the target differs from one right of it (:func:`crt_core.geometry.displacement`);
- ``position``: each region's box x_G (eq. 2) projected into h_V in the CRB, so the encoder knows where in the
  image a region is;
- ``relations``: the learned same-kind similarity of each context region to the target and the own-detection
  flag into the CRB, trained by the pairwise objective (:mod:`crt_core.models.relations`);
- ``plan``: the spatial plan, a decision "this sentence needs a spatial expression" on BOS
  (:mod:`crt_core.models.spatial_plan`);
- ``source_bin``: the bin holding the target, through the destination's projection, on the target slot, so
  "the red can in the top left box" can be said of the target's own bin;
- ``best``: all of them together, the plan head reading the look-alike score alone (``model.crt.plan_inputs``), which
  tells look-alike targets from the others better on new objects than a head on the target slot;
- ``best_averaged``: ``best`` trained with weight averaging (:data:`WEIGHT_AVERAGING`), the one variant whose
  training recipe differs from the faithful CRT's, so its row measures what the averaging adds.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from crt_core.config import ModelConfig, Profile, TrainConfig
from crt_core.errors import UserError
from crt_core.model_config import model_field, with_model_fields


@dataclass(frozen=True)
class Variant:
    name: str
    description: str
    model_fields: Mapping[str, Any]                                             # path under model -> value
    train_fields: Mapping[str, Any] = dataclasses.field(default_factory=dict)   # TrainConfig fields it sets


_ALL = {"displacement_variant": "signed", "crt.position_in_crb": True, "crt.relations": "learned",
        "crt.spatial_plan": True, "crt.plan_inputs": "score", "crt.source_bin": True}
# Weight averaging, a training recipe of its own row: a moving average of the weights validated and kept
# (train.weight_ema), and the average of the best and final weights kept when validation scores it higher
# (train.average_best_last). The measurements behind it: docs/decisions.md.
WEIGHT_AVERAGING = {"weight_ema": 0.999, "average_best_last": True}
# Every variant trains under the faithful CRT's rule (the same caps, patience, schedule and no weight averaging),
# so that a comparison of two rows never rests on one being trained longer or averaged; a variant that changes
# the training recipe is its own row, named by it.
VARIANTS: dict[str, Variant] = {v.name: v for v in (
    Variant("signed", "signed geometry", {"displacement_variant": "signed"}),
    Variant("position", "position in the CRB", {"crt.position_in_crb": True}),
    Variant("relations", "learned relations", {"crt.relations": "learned"}),
    Variant("plan", "spatial plan", {"crt.spatial_plan": True}),
    Variant("source_bin", "source bin", {"crt.source_bin": True}),
    Variant("best", "signed geometry + position + relations + spatial plan on the look-alike score + source bin",
            _ALL),
    Variant("best_averaged", "variant best + moving weight average + best/final weight average", _ALL,
            train_fields=WEIGHT_AVERAGING),
)}


ADDON_FIELDS = tuple(sorted({k for v in VARIANTS.values() for k in v.model_fields}))
TRAIN_FIELDS = tuple(sorted({k for v in VARIANTS.values() for k in v.train_fields}))


def variant_of(profile: Profile) -> str:
    """The name of the variant whose add-on model fields and training fields ``profile`` has ("" for the faithful
    CRT or a combination that no variant names): what a checkpoint says it is when no ``run.json`` came with it
    (a run ``crt train`` made)."""
    model_default, train_default = ModelConfig(), TrainConfig()
    changed = {k for k in ADDON_FIELDS if model_field(profile.model, k) != model_field(model_default, k)}
    changed_train = {k for k in TRAIN_FIELDS if getattr(profile.train, k) != getattr(train_default, k)}
    for v in VARIANTS.values():
        if (set(v.model_fields), set(v.train_fields)) == (changed, changed_train) and all(
                model_field(profile.model, k) == val for k, val in v.model_fields.items()):
            return v.name
    return ""


def check_variant(name: str) -> Variant:
    if name not in VARIANTS:
        raise UserError(f"--variant {name!r}: unknown CRT variant; choose one of {sorted(VARIANTS)}")
    return VARIANTS[name]


def variant_profile(profile: Profile, variant: str) -> Profile:
    """``profile`` with the variant's model fields and training fields set ("" is the faithful CRT: the profile
    itself)."""
    if not variant:
        return profile
    v = check_variant(variant)
    return dataclasses.replace(profile, model=with_model_fields(profile.model, v.model_fields),
                               train=dataclasses.replace(profile.train, **v.train_fields))


def variant_method(method: str, variant: str) -> str:
    """The method label a variant's results load with: ``crt-<variant>`` (the method itself without one)."""
    if variant and method != "crt":
        raise UserError(f"--variant {variant!r}: a CRT variant; --method {method!r} has none")
    return f"{method}-{variant}" if variant else method


SCST_DIR = "scst"                 # RUN/scst/: the run fine-tuned by SCST (crt_core.experiments.scst_runs)
SCST_SUFFIX = "+scst"             # its method label: "crt+scst", "crt-best+scst"
SCST_ROW = "SCST (reward CIDEr-D)"


def variant_label(method: str) -> str | None:
    """The row name of a variant's method label ("crt-plan" → "CRT + spatial plan", "crt+scst" → "CRT + SCST
    (reward CIDEr-D)"); None for the paper's methods."""
    if method.endswith(SCST_SUFFIX):
        base = method[: -len(SCST_SUFFIX)]
        return f"{variant_label(base) or base.upper()} + {SCST_ROW}"
    if not method.startswith("crt-"):
        return None
    v = VARIANTS.get(method[4:])
    return f"CRT + {v.description}" if v else None


MAIN_JOB_VARIANTS = ("signed", "position", "relations", "best")
# The single-component rows are diagnostics (no claim tests them): the main job trains them on its first seed only,
# so that every run can train to its plateau within the job's budget; `crt grid --variant NAME` trains every seed.
DIAGNOSTIC_VARIANTS = ("signed", "position", "relations")


def main_job_seeds(profile_name: str, variant: str, seeds: tuple[int, ...]) -> tuple[int, ...]:
    """The seeds the main job of ``profile_name`` trains ``variant`` on: the first for a diagnostic variant under
    the default profile, else all of ``seeds``."""
    return seeds[:1] if profile_name == "default" and variant in DIAGNOSTIC_VARIANTS else seeds


# The paper's thesis (context lets CRT single out the target, section I) tested on a variant too: the variant under
# condition (f), the paper's ablation without the context stream X_cont, against itself under (g), on unique
# identification of look-alike targets (the claims row of crt_core.report.tables.claims). Such a run feeds a claim,
# so the main job trains it on every seed, by the rule of every run; under smoke (CI and the notebook checks) the
# variant trains under (g) alone, as the other variants do there.
CONTEXT_ABLATION = "f"
THESIS_VARIANTS = ("best",)


def main_job_conditions(profile_name: str, variant: str) -> tuple[str, ...]:
    """The ablation conditions the main job of ``profile_name`` trains ``variant`` under: (g), and
    :data:`CONTEXT_ABLATION` (f) too for a variant the thesis is tested on (:data:`THESIS_VARIANTS`) outside the
    smoke profile."""
    thesis = variant in THESIS_VARIANTS and profile_name != "smoke"
    return ("g", CONTEXT_ABLATION) if thesis else ("g",)


def default_variants(profile_name: str) -> tuple[str, ...]:
    """The variants a profile's main job trains beside the faithful CRT, 3 seeds each under ``default``: the rows
    the disambiguation study reports (signed geometry, position, relations, and all of them together; "best" under
    (f) too, :func:`main_job_conditions`), so that each part that "best" adds on the paper's geometry and relations
    shows on its own. ``plan`` and
    ``source_bin`` alone are one command away (``crt grid --variant plan``); under ``smoke`` (CI and notebook
    checks) the combination alone shows the rows work."""
    return ("best",) if profile_name == "smoke" else MAIN_JOB_VARIANTS
