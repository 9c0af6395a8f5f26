"""The value types of the command line's flags (argparse ``type=``), shared by the commands and
by the recorded command lines that ``birotor reproduce --retune`` runs again
(:mod:`birotor.tuning`).  Importing this imports nothing heavy: a refused value is answered
before JAX loads.
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable


def number(name: str, integer: bool = False, minimum: float = 0.0,
           below: int = 2**63) -> Callable[[str], float | int]:
    """argparse type: a finite number > ``minimum``, or an integer in ``[minimum, below)``."""
    from birotor.config import parse_number, shorten

    what = (f"an integer >= {minimum:g} and below {below}" if integer
            else f"a finite number > {minimum:g}")

    def conv(text: str) -> float | int:
        if len(text) > 40:
            raise argparse.ArgumentTypeError(f"{name} must be {what}, got {shorten(text)}")
        try:
            if integer and not text.strip().lstrip("+-").isdigit() or not text.isascii():
                raise ValueError(text)
            v: float | int = int(text) if integer else parse_number(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {what}, got {shorten(text)}") from None
        ok = minimum <= v < below if integer else (math.isfinite(v) and v > minimum)
        if not ok:
            raise argparse.ArgumentTypeError(f"{name} must be {what}, got {shorten(text)}")
        return v
    return conv


def seed(name: str = "--seed") -> Callable[[str], int]:
    """argparse type: a seed, checked by :func:`birotor.noise.check_seed` (the one seed check);
    text that is not a decimal integer is refused by it as it stands."""
    from birotor.config import ConfigError
    from birotor.noise import check_seed

    def conv(text: str) -> int:
        decimal = len(text) <= 40 and re.fullmatch(r"\s*[+-]?[0-9]+\s*", text) is not None
        try:
            return check_seed(int(text) if decimal else text, name)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return conv


__all__ = ["number", "seed"]
