"""Pure scorers: they judge generated instructions against references and scenes, and never train, decode or
render (the layers are in docs/architecture.md).

    :mod:`.metrics`          BLEU4, ROUGE-L, METEOR and CIDEr-D (and SPICE when its jars exist), ×100
    :mod:`.java`, :mod:`.spice`  the Java side: the PTB tokenizer, a long-lived METEOR, SPICE
    :mod:`.meteor_server`    one METEOR process shared by the processes of a job ($CRT_METEOR_SERVER=1)
    :mod:`.units`            which sentence is scored against which references (object or instruction unit)
    :mod:`.predictions`      a run's predictions file, written and read back with every line checked
    :mod:`.object_scores`    per-object scores of a run (BLEU-4 n-gram statistics), cached for the bootstrap
    :mod:`.bootstrap`        paired bootstrap over test images, and the percentile interval of a mean
    :mod:`.destination`      a rule-based parser: which bin does a sentence send the object to?
    :mod:`.target_check`     on synthetic data: does a sentence name the target's category and colours?
    :mod:`.identification`   does a sentence single out the target among look-alikes?
    :mod:`.expression_kinds` per kind of spatial expression (source bin, position, neighbour): written, true
    :mod:`.error_categories` the paper's error categories, decided automatically
    :mod:`.diagnostics`      output diagnostics: distinct sentences, length, spatial share, collapse
    :mod:`.fluency`          a colour written twice within one object description
    :mod:`.welch`            Welch's t from reported means ± std (does a paper's own table separate two rows?)
"""
