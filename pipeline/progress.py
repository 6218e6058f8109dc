"""Progress of ``tirepipe run``: one bar per stage on a terminal, plain lines otherwise."""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Callable
from typing import TextIO

STAGE_ORDER = ("ingest", "features", "report")


class Progress:
    """Counts the finished items of each stage.

    On a terminal (``stream.isatty()``) every stage gets a tqdm bar on ``stream``; otherwise each
    finished item prints one line ``[stage i/n] item: what happened``, for logs and the journal.
    """

    def __init__(self, stream: TextIO | None = None, bars: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.bars = self.stream.isatty() if bars is None else bars
        self.totals: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._bars: dict = {}

    def add(self, stage: str, items: int) -> None:
        """``items`` more items to do in ``stage``."""
        self.totals[stage] = self.totals.get(stage, 0) + items
        self.counts.setdefault(stage, 0)
        if self.bars:
            bar = self._bar(stage)
            bar.total = self.totals[stage]
            bar.refresh()

    def done(self, stage: str, item: str, what: str) -> None:
        """One item of ``stage`` finished (``what``: ran 1.2 s, up to date, failed: ...)."""
        self.counts[stage] = self.counts.get(stage, 0) + 1
        total = max(self.totals.get(stage, 0), self.counts[stage])
        if self.bars:
            bar = self._bar(stage)
            bar.set_postfix_str(f"{item}: {what}"[:60], refresh=False)
            bar.update(1)
        else:
            print(f"[{stage} {self.counts[stage]}/{total}] {item}: {what}", file=self.stream, flush=True)

    def _bar(self, stage: str):
        if stage not in self._bars:
            from tqdm import tqdm

            position = STAGE_ORDER.index(stage) if stage in STAGE_ORDER else len(self._bars)
            self._bars[stage] = tqdm(
                total=self.totals.get(stage, 0),
                desc=f"{stage:<8}",
                unit="item",
                file=self.stream,
                position=position,
                leave=True,
                ncols=shutil.get_terminal_size().columns,  # 80 where the terminal reports no size
            )
        return self._bars[stage]

    def close(self) -> None:
        for bar in self._bars.values():
            bar.close()
        self._bars.clear()


class Silent(Progress):
    """No output (library use and tests)."""

    def __init__(self) -> None:
        super().__init__(stream=sys.stderr, bars=False)

    def done(self, stage: str, item: str, what: str) -> None:
        self.counts[stage] = self.counts.get(stage, 0) + 1


class WithinItem:
    """Progress inside one long item (a big file being ingested), called as ``(what, fraction)``.

    Prints ``[stage i/n] item: what NN%`` at most once every ``interval_s`` and nothing at all for an
    item done within the first interval, so short files stay quiet. On a terminal the line goes
    through ``tqdm.write``, above the stage bars. Works in any process: a worker prints to its own
    stderr.
    """

    def __init__(
        self,
        label: str,
        stream: TextIO | None = None,
        interval_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.interval_s = interval_s
        self.clock = clock
        self.last = clock()
        self.lines = 0

    def __call__(self, what: str, fraction: float) -> None:
        now = self.clock()
        if now - self.last < self.interval_s:
            return
        self.last = now
        line = f"{self.label}: {what} {min(max(fraction, 0.0), 1.0) * 100:.0f}%"
        self.lines += 1
        if self.stream.isatty():
            from tqdm import tqdm

            tqdm.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)
