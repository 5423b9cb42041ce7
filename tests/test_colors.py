"""The one implementation of each colour encoding (colors.py) and of the --max-blocks refusal, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from voxelize_cli.colors import (
    finite_vertex_colors,
    linear_to_rgba_bytes,
    rgba_bytes_to_linear,
    rgba_keys,
    rgba_of_keys,
)
from voxelize_cli.errors import LimitError
from voxelize_cli.voxelizers.grid import check_max_blocks


def test_rgba_keys_by_hand():
    rgba = np.array([[0x12, 0x34, 0x56, 0x78], [255, 0, 0, 255], [0, 0, 1, 0]], np.uint8)
    keys = rgba_keys(rgba)
    assert keys.dtype == np.uint32 and keys.tolist() == [0x12345678, 0xFF0000FF, 0x00000100]
    assert rgba_keys(rgba[None]).shape == (1, 3)  # any leading shape
    np.testing.assert_array_equal(rgba_of_keys(keys), rgba)
    np.testing.assert_array_equal(rgba_of_keys(keys.astype(np.uint64)), rgba)  # dominant colours pack into uint64
    assert sorted(keys.tolist()) == [0x100, 0x12345678, 0xFF0000FF]  # red first, then green, blue, alpha


def test_srgb_round_trip_of_every_byte():
    rgba = np.stack([np.arange(256)] * 4, axis=1).astype(np.uint8)
    np.testing.assert_array_equal(linear_to_rgba_bytes(rgba_bytes_to_linear(rgba)), rgba)
    assert rgba_bytes_to_linear(np.array([128, 0, 0, 128], np.uint8))[0] == pytest.approx(0.2158605)  # IEC 61966-2-1
    assert rgba_bytes_to_linear(np.array([128, 0, 0, 128], np.uint8))[3] == pytest.approx(128 / 255)  # alpha linear


def test_finite_vertex_colors():
    got = finite_vertex_colors(np.array([np.nan, np.inf, -np.inf, 0.25]))
    assert got.tolist() == [1.0, 1.0, 0.0, 0.25]


def test_check_max_blocks_wording():
    check_max_blocks(10, 10)  # at the limit: fine
    with pytest.raises(LimitError, match=r"^the output would have about 12,000 blocks, more than --max-blocks 10; "
                                         r"use a larger --block-size or raise --max-blocks$"):
        check_max_blocks(12_000, 10, prefix="about ")
    with pytest.raises(LimitError, match=r"would have at least 11 blocks \(why\), more than"):
        check_max_blocks(11.7, 10, prefix="at least ", detail=" (why)")
