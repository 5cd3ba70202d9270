"""``python -m crt_core.cli``: the same as the ``crt`` console script (used by torchrun for DDP)."""
import sys

from crt_core.cli.commands import main

sys.exit(main())
