"""Experiments: what drives training and scoring over many runs and writes the results store.

    :mod:`.grid`             method × condition × seed, each run trained, decoded and scored into its folder
    :mod:`.results`          the results store as a table, and mean ± std with bootstrap intervals over seeds
    :mod:`.parallel_runs`    runs two at a time in forked workers
    :mod:`.rerank_runs`, :mod:`.rerank_study`  listener-reranked decoding of finished runs, tuned on valid
    :mod:`.listener_runs`    the evaluation listener and its scores of every run
    :mod:`.calibration`      the training-free rows: constant sentence, nearest neighbour, human leave-one-out
    :mod:`.augment`, :mod:`.augmentation_study`  the augmentation export (``crt augment``) and its study
    :mod:`.generate`         instructions for one image (``crt generate``)
    :mod:`.export`, :mod:`.model_folder`  the shipped model folder (``crt export-model``)
    :mod:`.notebook_params`  the notebooks' profile parameters
    :mod:`.progress`         progress lines with the time left (the grid, the report's pages, the main job)
"""
