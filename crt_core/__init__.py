"""crt_core: the reference companion to the Case Relation Transformer (Kambara & Sugiura, RA-L 2021).

Modules, one concept each:

- ``config``      dataclass configs and the named profiles ``smoke``, ``default`` and ``paper``
- ``data``        the PFN-PIC reader and validator, the synthetic generator, splits and vocabulary
- ``features``    backbones, region crops and the cached feature store
- ``geometry``    boxes, the displacement Λ and its sinusoidal embedding (unnumbered Λ; f_em of eq. 3)
- ``models``      box attention, CRT/ORT, SAT and ABEN behind one interface
- ``decoding``    greedy and batched, KV-cached beam search
"""

__version__ = "0.1.0"
