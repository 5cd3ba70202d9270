"""The sentences a reader is told, filled from the records by code and checked against them.

:mod:`.takeaways`          "What this showed": each notebook's closing sentences, filled from this run's numbers
:mod:`.ablation_takeaways` notebook 04's sentences on the ablations, every verdict the claims table's own
:mod:`.lookalike_story`    notebook 04's look-alike story, from the disambiguation records and the claims rows
:mod:`.attention_reading`  one sentence's cross-attention read by role (notebook 05) and the sentences built on it
:mod:`.readme_results`     the README's results paragraph and table, generated from the claims table
:mod:`.notebook_time`      a notebook's measured time in the last main job (its "How long" line)
:mod:`.sentence_check`     checks that a generated sentence says only what its record holds
"""
