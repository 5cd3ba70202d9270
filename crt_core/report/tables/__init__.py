"""The paper's tables and the claims tested on our runs, rendered from what the experiments wrote.

:mod:`.tables`               writes every table of a profile (``paper_tables/<profile>/``, Markdown and LaTeX): Table I,
                             the MOS and error tables, and the claims and disambiguation tables
:mod:`.tables_methods`       Tables II and III in full beside the paper, and their per-seed supplements
:mod:`.table_format`         cells and tables as data, and their Markdown and LaTeX renderings
:mod:`.table_disambiguation` ours: does each method's output single out look-alike targets, and how (also per kind
                             of spatial expression)
:mod:`.calibration_table`    the calibration rows beside the paper's ORT and CRT
:mod:`.claims`               each of the paper's orderings with a paired image-bootstrap interval and a verdict
:mod:`.claims_record`        the claims rows read back, so every verdict a sentence states is the table's own
:mod:`.claims_tally`         the claims table counted for a reader (the paper's rows and ours, trivial, contradicted)
:mod:`.paper_numbers`        the paper's published numbers (the only place they are typed)
:mod:`.provenance`           where a table's numbers come from: the provenance footer of every table
"""
