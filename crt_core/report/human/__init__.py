"""The paper's two human evaluations: the samples, the offline rating pages, their import and analysis.

:mod:`.error_analysis`   the error-analysis sheet: a seeded sample of CRT outputs in the paper's categories
                         (STE, MTE, DE, SE, O), and the predictions and sheets it reads
:mod:`.mos`              the blinded mean-opinion-score sheet, its hidden key and its significance test
:mod:`.human_pages`      static offline web pages for both studies (``crt human mos`` / ``crt human errors``)
:mod:`.human_template`   the single-file page: HTML, CSS and JavaScript, no external resource
:mod:`.human_import`     ``crt human import``: the pages' CSVs checked against the key, then the MOS / error tables
:mod:`.human_simulation` simulated raters with known effects, in the exact form the page exports
"""
