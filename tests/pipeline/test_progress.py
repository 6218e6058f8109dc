"""Progress inside a long item: at most one line a second, none for a short item."""

from __future__ import annotations

import io

from pipeline.progress import WithinItem


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_long_item_prints_at_most_one_line_a_second_with_its_percentage():
    stream, clock = io.StringIO(), _Clock()
    progress = WithinItem("[ingest 2/5] kona", stream=stream, clock=clock)
    for step in range(1, 81):  # 80 calls over 5 s
        clock.now += 1 / 16
        progress("turnonlog.log", step / 80)
    lines = stream.getvalue().splitlines()
    assert lines == [
        "[ingest 2/5] kona: turnonlog.log 20%",
        "[ingest 2/5] kona: turnonlog.log 40%",
        "[ingest 2/5] kona: turnonlog.log 60%",
        "[ingest 2/5] kona: turnonlog.log 80%",
        "[ingest 2/5] kona: turnonlog.log 100%",
    ]


def test_an_item_done_within_a_second_prints_nothing():
    stream, clock = io.StringIO(), _Clock()
    progress = WithinItem("[ingest 1/1] run", stream=stream, clock=clock)
    for step in range(10):
        clock.now += 0.09
        progress("small.blf", step / 10)
    assert stream.getvalue() == ""
