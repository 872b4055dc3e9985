"""The one rule for seeds, everywhere a seed is taken (``replay``, :func:`cachesim.replay.replay`,
``synth``, ``record``, sweep files): an integer in ``[0, 2**32)``, given as an integer.

A seed outside that range used to be reduced modulo ``2**32`` without a word (``--seed
4294967296`` gave seed 0's numbers while the output said 4294967296), and the Python API took
``"0"``, ``1.7`` and ``True``. Refusing them keeps every seed a run reports the seed it used.
Imports nothing of cachesim but :mod:`cachesim.errors`.
"""

from __future__ import annotations

import argparse
import numbers
from typing import Any

from cachesim.errors import ConfigError

SEED_LIMIT = 2 ** 32
"""Seeds are integers in ``[0, SEED_LIMIT)``: what numpy's and the draws' 32-bit words hold."""


def check_seed(value: Any, what: str = "seed") -> int:
    """``value`` as an ``int`` if it is an integer (not a bool, a float or a string) in
    ``[0, 2**32)``; else :class:`ConfigError` naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not 0 <= int(value) < SEED_LIMIT:
        raise ConfigError(f"{what}: expected an integer in [0, 2**32); got {value!r}")
    return int(value)


def seed_arg(text: str) -> int:
    """An ``argparse`` type for ``--seed``: a decimal integer under :func:`check_seed`."""
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer in [0, 2**32); got {text!r}") from None
    try:
        return check_seed(value)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("seed: ")) from None
