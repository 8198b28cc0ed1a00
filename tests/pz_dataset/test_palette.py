"""pz_dataset.palette: the one instance palette of pz show and the MCAP, Rerun and USD
exports."""

from __future__ import annotations

import numpy as np
import pytest

from pz_dataset.palette import (
    BACKGROUND_GRAY,
    INSTANCE_PALETTE,
    instance_color,
    instance_colors,
)


def test_ids_take_their_palette_entry_and_zero_the_background():
    ids = np.array([[0, 1, 2], [12, 13, 25]], np.uint16)
    out = instance_colors(ids)
    assert out.shape == (2, 3, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(out[0, 0], [BACKGROUND_GRAY] * 3)
    np.testing.assert_array_equal(out[0, 1], INSTANCE_PALETTE[0])
    np.testing.assert_array_equal(out[0, 2], INSTANCE_PALETTE[1])
    np.testing.assert_array_equal(out[1, 0], INSTANCE_PALETTE[11])
    np.testing.assert_array_equal(out[1, 1], INSTANCE_PALETTE[0])  # repeats after 12
    np.testing.assert_array_equal(out[1, 2], INSTANCE_PALETTE[0])
    np.testing.assert_array_equal(instance_colors(ids, background=0)[0, 0], [0, 0, 0])
    assert [instance_color(k) for k in (1, 13)] == [tuple(INSTANCE_PALETTE[0].tolist())] * 2


def test_palette_is_distinct_and_read_only():
    assert INSTANCE_PALETTE.shape == (12, 3) and INSTANCE_PALETTE.dtype == np.uint8
    assert len(np.unique(INSTANCE_PALETTE, axis=0)) == 12
    assert not (INSTANCE_PALETTE == BACKGROUND_GRAY).all(axis=1).any()
    with pytest.raises(ValueError):
        INSTANCE_PALETTE[0] = 0
    out = instance_colors(np.array([1, 0]))
    out[0] = 7  # the result is a copy, the palette unchanged
    assert tuple(INSTANCE_PALETTE[0]) != (7, 7, 7)
