"""The special tokens and their ids, shared by the vocabulary (``data/vocab.py``) and the models.

A model knows tensors of token ids, not files: it needs only which id pads, which starts and which ends a
sentence. Every vocabulary starts with these four entries in this order.
"""
PAD, BOS, EOS, UNK = "<pad>", "<bos>", "<eos>", "<unk>"
SPECIALS = (PAD, BOS, EOS, UNK)
PAD_ID, BOS_ID, EOS_ID, UNK_ID = 0, 1, 2, 3
