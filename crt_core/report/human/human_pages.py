"""Static, offline web pages for the paper's two human evaluations: the MOS study and the error annotation.

``crt human mos --run ABEN_RUN --run CRT_RUN --out DIR`` and ``crt human errors --run CRT_RUN --out DIR`` write::

    DIR/page/index.html      the page (HTML, CSS, JavaScript and the items inline; no server, no network)
    DIR/page/images/*.jpg    one picture per item: the scene, the target box light blue, the destination red
    DIR/key.csv              the hidden key (which system wrote which row); never copied into the page
    DIR/study.json           study id, seed, runs, profile, the practice item's key (for the importer)

Give raters the ``page/`` folder (a USB stick will do); they open ``index.html``, type a rater id, rate with the
keyboard and press *Export CSV*; collect the CSVs into DIR and run ``crt human import DIR/*.csv``
(:mod:`crt_core.report.human.human_import`).

**The paper's design** (docs/design.md §1, section V-C/V-D of the paper). MOS: 50 test images at random, the
reference, ABEN and CRT sentences in random order, each rated for intelligibility on 1 Very bad, 2 Bad,
3 Normal, 4 Good, 5 Very good. The sample and the blinded key come from :func:`crt_core.report.human.mos.mos_sheet` (rows
anonymised as ``r0001``…, shuffled together). Error analysis: 100 random CRT outputs, each error put in one of
STE / MTE / DE / SE / O by its main cause; the sample comes from :func:`crt_core.report.human.error_analysis.error_sheet`.

**Practice.** Each page opens with one practice item that is not scored: an (image, object) of the test split
outside the sample (:func:`pick_practice`, seeded), with a reference instruction (MOS) or the run's output (errors).
The rater answers it like any other; the answer is never exported, and the page says so. Its key is in
``study.json``, never in the page.

**Blinding.** The page holds only anonymous row ids, the picture and the sentence: no system name, and the
rows' order is shuffled again *per rater* in the browser (a seeded PRNG of the study seed and the rater id), so
two raters see different orders and one rater always the same. The study id is a hash of the key file; every
exported row carries it, so a sheet from another study is refused on import.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from crt_core.config import get_profile
from crt_core.data.loading import load_scenes
from crt_core.data.prepare import ensure_dataset
from crt_core.data.records import Scene, ref_key
from crt_core.errors import InputNotFound, UserError
from crt_core.folders import claim_folder
from crt_core.experiments.progress import progress_bar
from crt_core.paths import display_paths, read_json, resolve
from crt_core.report.figures.attention_viz import scene_bins, scene_image
from crt_core.report.human.error_analysis import REFERENCE_SEPARATOR, error_sheet, read_predictions
from crt_core.report.human.human_template import PAGE_TEMPLATE
from crt_core.report.human.mos import mos_sheet
from crt_core.report.figures.viz import draw_scene

MOS_SCALE = ((1, "Very bad"), (2, "Bad"), (3, "Normal"), (4, "Good"), (5, "Very good"))
# One line per level for the raters. The paper gives the labels only; these readings of intelligibility (how clear
# the instruction is to read, not whether it is correct) are ours.
MOS_LEVEL_HINTS = {1: "cannot be understood", 2: "hard to understand: much of it is unclear",
                   3: "understandable with some effort", 4: "clear, with small flaws",
                   5: "perfectly clear and natural"}
SECONDS_PER_ITEM = 10   # the page's time estimate per sentence (an assumption, stated on the page as such)
# The paper's error categories with its definitions and examples (section V-D; docs/design.md §1).
ERROR_DEFINITIONS = (
    ("STE", "Serious target object error",
     "a serious error in the target's colour and/or shape (\"white gloves\" described as \"white and green box\")"),
    ("MTE", "Minor target object error",
     "a minor error in the target's colour or shape (\"blue and white striped sandals\" described as "
     "\"blue and white tube\")"),
    ("DE", "Destination error", "the wrong destination (\"the top-right box\" described as \"the left lower box\")"),
    ("SE", "Spatial referring expression error",
     "a wrong spatial expression for the target or the destination (\"to the box with the blue flip flop\" "
     "where there is none)"),
    ("O", "Others", "any other error (a repetition such as \"white and white bottle\", broken grammar, an empty "
                    "sentence)"),
)
PAGE_DIR, IMAGE_DIR, KEY_FILE, STUDY_FILE = "page", "images", "key.csv", "study.json"


class StudyExists(UserError, FileExistsError):
    """The output folder already holds a study whose ratings may have been collected."""


# ------------------------------------------------------------------------------------------------ the runs
def run_method(run_dir: Path) -> str:
    """The method of a run folder (``run.json``'s ``method``, e.g. "crt")."""
    run_file = run_dir / "run.json"
    if not run_file.is_file():
        raise InputNotFound(f"--run: {run_file}: not found (is {run_dir} a run folder of results/runs/?)")
    stored = read_json(run_file)
    method = stored.get("method") if isinstance(stored, dict) else None
    if not isinstance(method, str) or not method:
        raise UserError(f"{run_file}: line 1: field 'method' is missing")
    return method


def run_profile(run_dir: Path) -> str | None:
    try:
        return json.loads((run_dir / "run.json").read_text(encoding="utf-8")).get("profile")
    except (OSError, json.JSONDecodeError):
        return None


def run_data_dir(run_dir: Path, data: str | Path | None = None) -> Path:
    """The dataset a run was tested on: ``data`` when given, else ``config.json``'s recorded data folder when it
    still exists, else the run's profile's dataset (generated if synthetic, :func:`ensure_dataset`)."""
    if data is not None:
        return Path(data)
    cfg_file = run_dir / "config.json"
    if cfg_file.is_file():
        stored = read_json(cfg_file)
        recorded = ((stored.get("data_provenance") if isinstance(stored, dict) else None) or {}).get("data_dir")
        if recorded and (resolve(recorded) / "en.validation.jsonl").is_file():   # repo-relative when inside
            return resolve(recorded)
    profile = run_profile(run_dir)
    if profile is None:
        raise InputNotFound(f"{run_dir}: cannot tell which dataset the run used; pass --data DIR")

    return ensure_dataset(get_profile(profile).data, progress=False)


def check_sample_size(n: int, got: int) -> None:
    """``--n`` items asked for, ``got`` sampled: fewer means the runs have fewer test items than asked."""
    if got < n:
        raise UserError(f"--n {n}: the runs have only {got} test items to sample; ask for at most {got}")


def test_scenes(data_dir: Path) -> list[Scene]:
    return load_scenes(data_dir, "validation")


# ------------------------------------------------------------------------------------------------ pictures
def render_item_images(scenes: Sequence[Scene], keys: Sequence[str], item_ids: Sequence[str], data_dir: Path,
                       out_dir: Path, progress: bool = False, what: str = "pictures") -> dict[str, str]:
    """One JPEG per item: the scene with the target (light blue) and the destination bin (red), as in the paper's
    Fig. 5 (:func:`crt_core.report.figures.viz.draw_scene`). Returns item_id → path relative to the page. ``progress``
    shows a bar on stderr ("what: k of n [elapsed, about ... left]"; off by default, as notebook 06 calls this)."""

    by_image = {s.image_file: s for s in scenes}
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {}
    with progress_bar(len(item_ids), what, enabled=progress, unit="picture") as bar:
        for key, item_id in zip(keys, item_ids):
            image_file, index = key.rsplit("#", 1)
            scene = by_image[image_file]
            fig, ax = plt.subplots(figsize=(7.2, 5.76))
            draw_scene(scene, scene_image(scene, data_dir), target_index=int(index),
                       bins=scene_bins(scene, data_dir), show_context=False, ax=ax)
            fig.subplots_adjust(0, 0, 1, 1)
            path = out_dir / f"{item_id}.jpg"
            fig.savefig(path, dpi=125, pil_kwargs={"quality": 88})      # JPEG: ~10x smaller than PNG for photos
            plt.close(fig)
            paths[item_id] = f"{IMAGE_DIR}/{path.name}"
            bar.update(1)
    return paths


# ------------------------------------------------------------------------------------------------ the page
def study_id(key: pd.DataFrame) -> str:
    """A short hash of the key's content: the same sample and shuffle give the same id."""
    return hashlib.sha256(key.to_csv(index=False).encode("utf-8")).hexdigest()[:12]


def page_html(study: dict[str, Any]) -> str:
    """The page with ``study`` (id, kind, seed, items, scale or categories) inline as JSON."""
    blob = json.dumps(study, ensure_ascii=False).replace("<", "\\u003c").replace(">", "\\u003e")
    title = "Sentence rating study" if study["kind"] == "mos" else "Error annotation study"
    return PAGE_TEMPLATE.replace("__TITLE__", title).replace("__STUDY_JSON__", blob)


def predictions_digest(runs: Sequence[str | Path]) -> dict[str, str]:
    """{run folder (repo-relative): sha256 of its ``predictions.jsonl``}: what a study's sentences were drawn
    from, recorded in its ``study.json`` so that a later job can tell whether the study still shows them."""
    files = {display_paths(str(run)): Path(run) / "predictions.jsonl" for run in runs}
    return {run: hashlib.sha256(f.read_bytes()).hexdigest() if f.is_file() else "missing" for run, f in files.items()}


def rater_files(out_dir: str | Path) -> list[Path]:
    """The raters' exported CSVs collected into a study folder (every CSV there but the key)."""
    return sorted(p for p in Path(out_dir).glob("*.csv") if p.name != KEY_FILE)


def existing_study(out_dir: str | Path, runs: Sequence[str | Path] | None = None) -> dict[str, Path] | None:
    """The paths of the study already in ``out_dir``; None when there is none, or (with ``runs``) when it was
    drawn from other predictions than those runs' current ones and no rater has answered it yet, so the caller
    rebuilds it (``overwrite=True``) and a committed page never shows the sentences of runs since retrained.
    Rerunning a notebook otherwise reuses a study rather than replacing a key whose answers may be out with
    raters; a study whose predictions changed after raters' CSVs were collected into it is a UserError naming
    its study.json, since those answers rate sentences no run holds any more."""
    out = Path(out_dir)
    if not ((out / KEY_FILE).is_file() and (out / STUDY_FILE).is_file() and (out / PAGE_DIR / "index.html").is_file()):
        return None
    found = {"page": out / PAGE_DIR / "index.html", "key": out / KEY_FILE, "study": out / STUDY_FILE}
    if runs is None:
        return found
    meta = read_json(out / STUDY_FILE)              # ValueError naming the file, line and column if malformed
    recorded = meta.get("predictions_sha256") if isinstance(meta, dict) else None
    if isinstance(recorded, dict) and sorted(recorded.values()) == sorted(predictions_digest(runs).values()):
        return found
    answered = rater_files(out)
    if answered:
        raise UserError(f"{out / STUDY_FILE}: field 'predictions_sha256' does not match the current predictions of "
                        f"{[str(r) for r in runs]}, but {len(answered)} rater CSV(s) are collected beside it "
                        f"({answered[0].name}, ...): they rate sentences that no run holds any more; import them "
                        "first or move the study folder away, then rebuild")
    return None


def _prepare_out(out: Path, overwrite: bool) -> None:
    """``out`` claimed for a study (:func:`crt_core.folders.claim_folder`: new, empty or a study folder of ours);
    one that holds a study's key only with ``overwrite``."""
    claim_folder(out, "human study", "--out",
                 legacy=lambda f: (f / KEY_FILE).is_file() or (f / "study.json").is_file())
    if (out / KEY_FILE).is_file() and not overwrite:
        raise StudyExists(f"{out / KEY_FILE}: a study is already there (its ratings would no longer match a new "
                          "key); choose another --out or pass --overwrite")
    out.mkdir(parents=True, exist_ok=True)


def pick_practice(candidates: Sequence[str], used: set[str], seed: int) -> str | None:
    """The practice item's (image, object) key: one of ``candidates`` outside the study's sample (seeded), so no
    rater sees a study item twice; None when the sample used every candidate (the page then has no practice)."""
    free = sorted(set(candidates) - used)
    if not free:
        return None
    return free[int(np.random.default_rng([seed, 1]).integers(len(free)))]


def _practice_page_item(scenes: Sequence[Scene], practice: tuple[str, str, list[str]] | None, data_dir: Path,
                        out: Path, with_references: bool) -> dict[str, Any] | None:
    """The page's practice entry (its image rendered as ``images/practice.jpg``) from (key, sentence, refs)."""
    if practice is None:
        return None
    key, sentence, refs = practice
    image = render_item_images(scenes, [key], ["practice"], data_dir, out / PAGE_DIR / IMAGE_DIR)["practice"]
    return {"image": image, "sentence": sentence, **({"references": refs} if with_references else {})}


def _write_study(out: Path, kind: str, key: pd.DataFrame, items: list[dict[str, Any]], seed: int,
                 runs: Sequence[Path], extra: dict[str, Any], practice: dict[str, Any] | None = None
                 ) -> dict[str, Path]:
    sid = study_id(key)
    key.to_csv(out / KEY_FILE, index=False)
    study = {"id": sid, "kind": kind, "seed": seed, "items": items, "practice": practice,
             "seconds_per_item": SECONDS_PER_ITEM}
    if kind == "mos":
        study["scale"] = [{"value": v, "label": label, "hint": MOS_LEVEL_HINTS[v]} for v, label in MOS_SCALE]
    else:
        study["categories"] = [{"code": c, "name": n, "definition": d} for c, n, d in ERROR_DEFINITIONS]
    page = out / PAGE_DIR / "index.html"
    page.write_text(page_html(study), encoding="utf-8")
    profiles = sorted({p for p in (run_profile(r) for r in runs) if p})
    meta = {"id": sid, "kind": kind, "seed": seed, "items": len(items), "runs": [str(r) for r in runs],
            "results_dir": str(Path(runs[0]).resolve().parent), "profile": profiles[0] if profiles else None,
            **extra}
    meta["predictions_sha256"] = predictions_digest(runs)
    meta = display_paths(meta)     # repo-relative run and data folders: the study folder gets committed
    (out / STUDY_FILE).write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
    return {"page": page, "key": out / KEY_FILE, "study": out / STUDY_FILE}


def build_mos_study(run_dirs: Sequence[str | Path], out_dir: str | Path, n: int = 50, seed: int = 0,
                    data: str | Path | None = None, overwrite: bool = False, progress: bool = False
                    ) -> dict[str, Path]:
    """The MOS page of an ABEN and a CRT run (their ``predictions.jsonl``) with the test references: ``n``
    items × 3 sentences, sampled and blinded by :func:`crt_core.report.human.mos.mos_sheet` with ``seed``.
    ``progress``: a bar with the time left while the pictures render (``crt human mos`` turns it on)."""
    runs = [Path(r) for r in run_dirs]
    by_method: dict[str, Path] = {}
    for r in runs:
        method = run_method(r)
        if method in by_method:
            raise UserError(f"--run {r}: a second {method!r} run (first: {by_method[method]}); give one ABEN and "
                            "one CRT run")
        by_method[method] = r
    if set(by_method) != {"aben", "crt"}:
        raise UserError(f"--run: the MOS study compares the reference, ABEN and CRT (the paper's design); got "
                         f"method(s) {sorted(by_method)} from {[str(r) for r in runs]}")
    data_dir = run_data_dir(by_method["crt"], data)
    scenes = test_scenes(data_dir)
    refs = {ref_key(s.image_file, i): list(o.instructions) for s in scenes for i, o in enumerate(s.objects)}
    sheet, key = mos_sheet(refs, read_predictions(by_method["aben"]), read_predictions(by_method["crt"]), scenes,
                           n=n, seed=seed)
    check_sample_size(n, int(key["item_id"].nunique()))
    out = Path(out_dir)
    _prepare_out(out, overwrite)
    first = key.drop_duplicates("item_id").sort_values("item_id")
    images = render_item_images(scenes, list(first["key"]), list(first["item_id"]), data_dir,
                                out / PAGE_DIR / IMAGE_DIR, progress=progress, what="crt human mos: pictures")
    items = [{"row": r.row_id, "item": r.item_id, "image": images[r.item_id], "sentence": r.sentence}
             for r in sheet.itertuples()]
    practice_key = pick_practice(list(refs), set(key["key"]), seed)
    practice = None
    if practice_key is not None:                  # a reference instruction of an object outside the sample
        choices = refs[practice_key]
        practice = (practice_key, choices[int(np.random.default_rng([seed, 2]).integers(len(choices)))], [])
    return _write_study(out, "mos", key, items, seed, [by_method["aben"], by_method["crt"]],
                        {"data_dir": str(data_dir), "n_items": int(key["item_id"].nunique()),
                         "practice": practice_key},
                        _practice_page_item(scenes, practice, data_dir, out, with_references=False))


def build_error_study(run_dir: str | Path, out_dir: str | Path, n: int = 100, seed: int = 0,
                      data: str | Path | None = None, overwrite: bool = False, progress: bool = False
                      ) -> dict[str, Path]:
    """The error-annotation page of one (CRT) run: ``n`` outputs sampled by
    :func:`crt_core.report.human.error_analysis.error_sheet` with ``seed``; the key is that sheet (with its automatic
    labels, which the page does not show) plus a ``row_id``. ``progress``: as in :func:`build_mos_study`."""
    run = Path(run_dir)
    run_method(run)
    data_dir = run_data_dir(run, data)
    scenes = test_scenes(data_dir)
    sheet = error_sheet(run, scenes, n=n, seed=seed)
    check_sample_size(n, len(sheet))
    sheet.insert(0, "row_id", [f"e{k:04d}" for k in sheet["sample"]])
    out = Path(out_dir)
    _prepare_out(out, overwrite)
    images = render_item_images(scenes, list(sheet["key"]), list(sheet["row_id"]), data_dir,
                                out / PAGE_DIR / IMAGE_DIR, progress=progress, what="crt human errors: pictures")

    items = [{"row": r.row_id, "item": r.row_id, "image": images[r.row_id], "sentence": r.generated,
              "references": r.references.split(REFERENCE_SEPARATOR)} for r in sheet.itertuples()]
    predictions = read_predictions(run)
    refs = {ref_key(s.image_file, i): list(o.instructions) for s in scenes for i, o in enumerate(s.objects)}
    practice_key = pick_practice([k for k in predictions if k in refs], set(sheet["key"]), seed)
    practice = None if practice_key is None else (practice_key, predictions[practice_key], refs[practice_key])
    return _write_study(out, "errors", sheet, items, seed, [run], {"data_dir": str(data_dir),
                                                                   "practice": practice_key},
                        _practice_page_item(scenes, practice, data_dir, out, with_references=True))
