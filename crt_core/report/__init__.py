"""What a person reads: the paper's tables, the claims, figures, notebook prose and the human-study pages, all
rendered from what the experiments wrote (``results/``); nothing here trains or decodes a caption model.

Tables and claims
    :mod:`.tables`, :mod:`.tables_methods`, :mod:`.table_format`  Tables I-III (Markdown and LaTeX) beside the paper
    :mod:`.paper_numbers`   the paper's published numbers (the only place they are typed)
    :mod:`.calibration_table` the calibration rows beside the paper's ORT and CRT
    :mod:`.claims`          each of the paper's orderings with a paired image-bootstrap interval and a verdict
    :mod:`.readme_results`  the README's results paragraph, generated from the claims table
    :mod:`.blind_rows`      the rows that see no target (SAT, ORT, CRT (a)/(b)/(d)), marked with their distinct sentences
    :mod:`.takeaways`       the notebooks' generated sentences
    :mod:`.notebook_time`   a notebook's measured time in the last main job (its "How long" line)
    :mod:`.provenance`      the provenance footer of every table
Figures and teaching
    :mod:`.viz`, :mod:`.figures`, :mod:`.attention_viz`, :mod:`.encoder_viz`, :mod:`.explorer`, :mod:`.primers`,
    :mod:`.explain`; :mod:`.figure_captions` the generated caption under each figure
Human studies
    :mod:`.error_analysis`  the paper's error categories (STE, MTE, DE, SE, O) on a seeded sample of outputs
    :mod:`.mos`             the blinded mean-opinion-score sheet and its significance test
    :mod:`.human_pages`, :mod:`.human_template`, :mod:`.human_import`  offline rating pages and their import
"""
