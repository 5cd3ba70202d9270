"""Does an augmented dataset carry what the model says at test time? (``crt augment`` against the run's own test
predictions.)

``crt augment`` writes, for every object and every destination but its own bin, the sentences a model generates.
For the annotated destination of each test object that is the query the run's test predictions answer, so with
the same decoding (beam search) the two must agree sentence for sentence, and the augmented file must single out
look-alike targets as often as the test predictions do (the checker of
:func:`crt_core.evaluation.identification.identification_scores`). :func:`compare_with_predictions` measures both.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

from crt_core.data.records import Scene, ref_key
from crt_core.errors import UserError
from crt_core.evaluation.identification import identification_scores


def annotated_destination_sentences(augmented_file: str | Path, scenes: Sequence[Scene]) -> dict[str, str]:
    """``<image>#<object>`` → the first kept sentence the augmented file holds for that object's *annotated*
    destination (objects whose query kept no sentence are absent). Lines name the file and line when malformed."""
    dest = {ref_key(s.image_file, i): o.dest_box for s in scenes for i, o in enumerate(s.objects)}
    out: dict[str, str] = {}
    path = Path(augmented_file)
    with open(path, encoding="utf-8") as f:
        for n, raw in enumerate(f, 1):
            if not raw.strip():
                continue
            try:
                line = json.loads(raw)
                image, objects = line["image_file"], line["objects"]
                for obj in objects:
                    key = ref_key(image, int(obj["generated"]["source_object"]))
                    if dest.get(key) == obj["dest_box"] and obj["instructions"]:
                        out.setdefault(key, obj["instructions"][0])
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
                raise UserError(f"{path}: line {n}: not an augmented line ({type(err).__name__}: {err})") from None
    return out


def compare_with_predictions(augmented: Mapping[str, str], predictions: Mapping[str, str],
                             scenes: Sequence[Scene]) -> dict[str, Any]:
    """The augmented sentences for the annotated destinations against the run's test ``predictions`` on the same
    objects: how many are identical, and unique identification of look-alike targets for each side."""
    keys = sorted(k for k in augmented if k in predictions)
    aug = identification_scores({k: augmented[k] for k in keys}, scenes)
    pred = identification_scores({k: predictions[k] for k in keys}, scenes)
    return {"objects": len(keys), "objects_without_a_kept_sentence": len(predictions) - len(keys),
            "identical_sentences": sum(augmented[k] == predictions[k] for k in keys),
            "unique_id_share_augmented": aug["unique_id_share"], "unique_id_share_predictions": pred["unique_id_share"],
            "unique_id_targets": aug["unique_id_targets"]}
