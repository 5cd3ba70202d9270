"""Everything that judges or reports generated instructions, after the models have written them.

The pipeline is data → features → models → decoding → training → experiments → **evaluation** → CLI. The
modules here read run folders (``predictions.jsonl``, ``metrics.json``) and scenes; none of them trains a
caption model.

Scoring a sentence
    :mod:`.metrics`        BLEU4, ROUGE-L, METEOR, CIDEr-D and (when its jars exist) SPICE, on the ×100 scale
    :mod:`.destination`    a rule-based parser: which bin does a sentence send the object to?
    :mod:`.target_check`   on synthetic data: does a sentence name the target's category and colours?
    :mod:`.listener`       a comprehension model that picks the target and bin from a sentence and the scene

Analyses a person reads
    :mod:`.error_analysis` the paper's error categories (STE, MTE, DE, SE, O) on a seeded sample of outputs
    :mod:`.mos`            the blinded mean-opinion-score sheet and its significance test
    :mod:`.tables`         results → the paper's Tables I-III (Markdown and LaTeX) beside the published numbers
    :mod:`.tables_methods` Tables II and III in full (both units, calibration rows, identification columns)
    :mod:`.claims`         each of the paper's orderings with a paired image-bootstrap interval and a verdict
    :mod:`.object_scores`  per-object scores of a run (BLEU-4 n-gram statistics), cached for the bootstrap
    :mod:`.readme_results` the README's results paragraph, generated from the claims table
    :mod:`.attention_viz`  the qualitative figure and the attention maps of notebook 05
"""
