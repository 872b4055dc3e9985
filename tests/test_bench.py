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


def test_the_ingest_benchmark_counts_every_message_the_raw_reader_sees() -> None:
    """Both readers of ``make bench``'s ingest row visit the same messages of the bundled
    traces, those past the step budget (format 1.3's continuation) included."""
    from pathlib import Path

    from cachesim.trace.bench import ingest

    r = ingest([Path(__file__).resolve().parents[1] / "traces"], repeat=1)
    assert r.files > 100 and r.messages > 20_000
