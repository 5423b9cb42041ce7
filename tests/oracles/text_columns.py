"""The 3MF writer's text columns as numpy made them before `_parsers.format_rows` (its "%.Nt" and "%d"): an
oracle for the tests. Lines of text made from numeric columns in numpy, without a Python loop over the rows: each field is a
matrix of ASCII digits padded with zero bytes, the line is the fields and the fixed text between them side by
side, and the padding is squeezed out of the whole block at once.
"""

from __future__ import annotations

import numpy as np

_ZERO = ord("0")


def _digits(values: np.ndarray, width: int) -> np.ndarray:
    """(n, width) uint8 decimal digits (0..9) of non-negative (n,) integers, most significant first: one
    vector divmod per digit position (on int32 where the values fit: several times faster than int64)."""
    rest = values.astype(np.int32) if len(values) == 0 or values.max() < 2**31 else values.copy()
    out = np.empty((len(values), width), np.uint8)
    for i in range(width - 1, -1, -1):
        rest, out[:, i] = np.divmod(rest, 10)
    return out


def integer_field(values: np.ndarray) -> np.ndarray:
    """(n, w) uint8: the decimal digits of non-negative (n,) integers, zero bytes before the first digit."""
    values = np.asarray(values, np.int64)
    if len(values) and values.min() < 0:
        raise ValueError("integer_field takes non-negative integers")
    width = len(str(int(values.max()))) if len(values) else 1
    powers = 10 ** np.arange(width - 1, -1, -1, dtype=np.int64)
    significant = (values[:, None] >= powers) | (powers == 1)  # no leading zeros; 0 itself is "0"
    return np.where(significant, _digits(values, width) + _ZERO, 0).astype(np.uint8)


def decimal_field(values: np.ndarray, places: int = 9) -> np.ndarray:
    """(n, w) uint8: finite (n,) floats rounded to `places` decimals, as "-12.5" (no trailing zeros, no point
    for a whole number, no "-0"), zero bytes where a row is shorter.

    Raises ValueError for values of 2^62 / 10^places or more in magnitude (the caller formats those otherwise).
    """
    values = np.asarray(values, np.float64)
    scaled = np.round(np.abs(values) * 10.0**places)
    if len(values) and not (np.isfinite(scaled).all() and scaled.max() < 2.0**62):
        raise ValueError("decimal_field takes finite values below 2^62 / 10^places")
    fixed = scaled.astype(np.int64)
    whole, fraction = fixed // 10**places, fixed % 10**places
    fraction_digits = _digits(fraction, places)
    # keep the fraction's digits up to its last non-zero one
    nonzero = fraction_digits != 0
    last = np.where(nonzero.any(axis=1), places - 1 - np.argmax(nonzero[:, ::-1], axis=1), -1)
    keep = np.arange(places)[None, :] <= last[:, None]
    point = np.where(last >= 0, ord("."), 0).astype(np.uint8)[:, None]
    sign = np.where((values < 0) & (fixed > 0), ord("-"), 0).astype(np.uint8)[:, None]
    return np.hstack([sign, integer_field(whole), point, np.where(keep, fraction_digits + _ZERO, 0).astype(np.uint8)])


def join_rows(parts: list) -> bytes:
    """The rows' text, row after row: `parts` are bytes (the same in every row) and (n, w) uint8 fields."""
    n = next(len(p) for p in parts if isinstance(p, np.ndarray))
    blocks = [np.broadcast_to(np.frombuffer(p, np.uint8), (n, len(p))) if isinstance(p, bytes) else p for p in parts]
    table = np.hstack(blocks)
    return table[table != 0].tobytes()
