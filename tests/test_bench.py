"""``make bench``'s summary of repeated timings: best, median and spread beside each other."""

from __future__ import annotations

import pytest

from cachesim.bench import repeat_stats


def test_best_median_and_spread_of_repeats() -> None:
    assert repeat_stats([2.0, 1.0, 4.0]) == (1.0, 2.0, 3.0)
    assert repeat_stats([1.0, 3.0]) == (1.0, 2.0, 2.0)
    assert repeat_stats([0.5]) == (0.5, 0.5, 0.0)
    with pytest.raises(ValueError, match="positive timings"):
        repeat_stats([])
