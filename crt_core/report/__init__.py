"""What a person reads: the paper's tables, the claims, figures, notebook prose and the human-study pages, all
rendered from what the experiments wrote (``results/``); nothing here trains or decodes a caption model.

:mod:`.tables`      the paper's Tables I-III (Markdown and LaTeX) beside its published numbers, the claims tested
                    on our runs, the disambiguation and calibration tables, the provenance footer of every table
:mod:`.figures`     the notebooks' figures (scenes, curves, Fig. 5, cross- and encoder attention, the explorer) and
                    the caption under each
:mod:`.prose`       the sentences a reader is told: each notebook's takeaways, the README's results paragraph, the
                    "How long" lines, and the checks that a generated sentence says only what its record holds
:mod:`.teaching`    worked examples of the paper's equations, primers, and the notebooks' exercises and solutions
:mod:`.human`       the paper's two human evaluations: the MOS and error-analysis samples, the offline rating
                    pages, their import and analysis
:mod:`.blind_rows`  the rows that see no target (SAT, ORT, CRT (a)/(b)/(d)), marked with their distinct sentences
                    wherever their numbers appear: read by the tables and the prose alike

Each subpackage's docstring lists its modules. Between them: the prose reads the tables (claims rows, the paper's
numbers, cells); a figure's caption and the geometry drift are :class:`.prose.takeaways.Takeaways`; the rating pages
draw with the figures; the tables read the studies' sheets and predictions (:mod:`.human.error_analysis`,
:mod:`.human.mos`) and write the README's paragraph (:mod:`.prose.readme_results`), and the studies' import renders
its tables with :mod:`.tables.tables`. No module imports in a circle (tests/test_architecture.py).
"""
