"""Byte sizes as people write them: ``85KB``, ``1.5MB``, ``64KiB``, ``4000``.

Decimal prefixes are powers of 1000 (1 KB = 1000 bytes, as in the paper's tables);
binary prefixes (KiB, MiB, GiB) are powers of 1024.
"""

from __future__ import annotations

import re

from nmc.errors import ConfigError

__all__ = ["parse_size", "format_size"]

_UNITS = {
    "": 1,
    "b": 1,
    "kb": 1000,
    "mb": 1000**2,
    "gb": 1000**3,
    "kib": 1024,
    "mib": 1024**2,
    "gib": 1024**3,
}
_SIZE_RE = re.compile(r"^\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*([a-zA-Z]*)\s*$")


def parse_size(text: str | int) -> int:
    """Number of bytes in a size string.

    Parameters
    ----------
    text : str or int
        ``"85KB"``, ``"85 kb"``, ``"1.5MB"``, ``"64KiB"``, ``"4000B"``, ``"4000"`` or an int.
        Units (case-insensitive): B, KB, MB, GB (powers of 1000), KiB, MiB, GiB (powers of 1024).

    Returns
    -------
    int
        Bytes, rounded to the nearest integer; always >= 1.

    Raises
    ------
    ConfigError
        For anything else (negative, zero, unknown unit, not a number).
    """
    if isinstance(text, bool):
        raise ConfigError(f"invalid size {text!r}: give a byte count such as 85KB or 4000")
    if isinstance(text, int):
        value, unit = float(text), ""
    else:
        m = _SIZE_RE.match(str(text))
        if m is None or m.group(2).lower() not in _UNITS:
            raise ConfigError(
                f"invalid size {text!r}: expected a number with an optional unit "
                "B, KB, MB, GB (x1000) or KiB, MiB, GiB (x1024), e.g. 85KB"
            )
        value, unit = float(m.group(1)), m.group(2).lower()
    n = int(round(value * _UNITS[unit]))
    if n < 1:
        raise ConfigError(f"invalid size {text!r}: a size must be at least 1 byte")
    return n


def format_size(n: int) -> str:
    """``85000 -> '85.0 KB'`` (decimal units), for messages."""
    if n < 1000:
        return f"{n} B"
    if n < 1000**2:
        return f"{n / 1000:.1f} KB"
    return f"{n / 1000**2:.2f} MB"
