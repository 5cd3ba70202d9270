"""crt_core: the reference companion to the Case Relation Transformer (Kambara & Sugiura, RA-L 2021).

The folders are the pipeline's layers; each imports only those above it (docs/architecture.md):

- foundations ``config`` (dataclass configs, the profiles ``smoke``, ``default``, ``paper``), ``tokens``,
  ``paths`` (project paths, atomic writes, hashes), ``geometry`` (boxes, the displacement Λ and its sinusoidal
  embedding; unnumbered Λ, f_em of eq. 3) and ``errors`` (user errors and environment failures)
- ``data``         the PFN-PIC reader and validator, the synthetic generator, splits and vocabulary
- ``models``       box attention, CRT/ORT, SAT and ABEN behind one interface; the listener's network
- ``features``     backbones, region crops, the detector-style context and the cached feature store
- ``decoding``     greedy, sampling, batched KV-cached beam search, listener reranking
- ``evaluation``   pure scorers: metrics, units, destination, identification, target checks, bootstrap
- ``training``     objective, loop, validation, checkpoints, the listeners' training
- ``experiments``  the grid and its results, reranked runs, calibration, augmentation, generation, export
- ``report``       tables, claims, figures, notebook prose, human-study pages
- ``jobs``         the main job (``crt reproduce``) and the paper-scale dry run
- ``bench``        speed benchmarks; ``cli``: the ``crt`` command
"""

__version__ = "0.1.0"
