"""The end-to-end jobs, which span the whole pipeline down to the report.

    :mod:`.reproduce`   the main job (``crt reproduce``, ``make paper``): the notebooks in order, the shipped model
    :mod:`.job_timing`  the main job's own timing record and the README paragraph generated from it
    :mod:`.scale`       the paper-scale dry run: every stage of the job timed on PFN-PIC-sized images
"""
