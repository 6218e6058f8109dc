"""The notes of a run's stages: what a user should know about a result that was still computed.

At ingest they are the readers' notices on the files that were still ingested, above all the
data that was lost (counted, against what the file itself announces); at features, a reference
the run needs that is missing (the standstill run of the SNRs). They travel from the readers'
:class:`ingest.model.Notice` to the task outcome, the manifest (``tirepipe status``: "recovered
with loss: ..."), the run summary of ``tirepipe run`` and, through
``OUT/ingested/run=<run>/_notes.json`` (the ``_`` keeps it out of Parquet dataset discovery),
the run's report page.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from ingest.model import Loss, Notice

NOTES_FILE = "_notes.json"


@dataclass(frozen=True)
class StageNote:
    """One note on one file of a run, or on the run.

    Attributes:
        file: the file, relative to the run folder (``""``: the run folder itself, or the run).
        reader: the reader that wrote the note (``"features"`` for a note of the features stage).
        message: the note in words.
        unit, kept, expected, stream: the counted loss (:class:`ingest.model.Loss`); ``unit`` is
            ``""`` when the note records no loss, ``expected`` is -1 when the file announces no count.
    """

    file: str
    reader: str
    message: str
    unit: str = ""
    kept: int = 0
    expected: int = -1
    stream: str = ""

    @property
    def is_loss(self) -> bool:
        return bool(self.unit)

    def count_text(self) -> str:
        """``"kept 4796 of 10000 rows of stream daq"`` (:meth:`ingest.model.Loss.describe`); ``""``
        for a note without loss."""
        if not self.is_loss:
            return ""
        expected = None if self.expected < 0 else self.expected
        return Loss(self.unit, self.kept, expected, self.stream).describe()

    def loss_text(self) -> str:
        """``"daq.tdms: kept 4796 of 10000 rows of stream daq"``; ``""`` for a note without loss."""
        return f"{self.file}: {self.count_text()}" if self.is_loss else ""

    def text(self) -> str:
        """The note as one line: ``file: message``."""
        return f"{self.file}: {self.message}" if self.file else self.message


def notes_from_notices(notices: Iterable[Notice], run_dir: Path) -> tuple[StageNote, ...]:
    """The readers' notices of one run as notes, files named relative to ``run_dir``."""
    notes = []
    for notice in notices:
        path = Path(notice.path)
        try:
            file = "" if path == run_dir else path.relative_to(run_dir).as_posix()
        except ValueError:
            file = path.name
        loss = notice.loss
        if loss is None:
            notes.append(StageNote(file, notice.reader, notice.message))
        else:
            expected = -1 if loss.expected is None else loss.expected
            notes.append(
                StageNote(file, notice.reader, notice.message, loss.unit, loss.kept, expected, loss.stream)
            )
    return tuple(notes)


def losses(notes: Sequence[StageNote]) -> list[StageNote]:
    return [n for n in notes if n.is_loss]


def loss_summary(notes: Sequence[StageNote]) -> str:
    """``"recovered with loss: a.tdms: kept 4796 of 10000 rows of stream daq; ..."``, or ``""``."""
    lost = losses(notes)
    return "recovered with loss: " + "; ".join(n.loss_text() for n in lost) if lost else ""


def dump_notes(notes: Sequence[StageNote]) -> str:
    """The notes as a JSON document (a list of objects), for the manifest and :data:`NOTES_FILE`."""
    return json.dumps([asdict(n) for n in notes], separators=(",", ":"), sort_keys=True)


def load_notes(document: str) -> tuple[StageNote, ...]:
    """Notes back from :func:`dump_notes`; an empty or unreadable document is no note."""
    try:
        items = json.loads(document or "[]")
        return tuple(StageNote(**item) for item in items)
    except (ValueError, TypeError):
        return ()


def write_notes_file(run_folder: Path, notes: Sequence[StageNote]) -> None:
    """``<run_folder>/_notes.json`` (written whole, then renamed); none when there is no note."""
    target = run_folder / NOTES_FILE
    if not notes:
        target.unlink(missing_ok=True)
        return
    tmp = run_folder / f".{NOTES_FILE}.tmp"
    tmp.write_text(dump_notes(notes) + "\n")
    os.replace(tmp, target)


def read_notes_file(run_folder: Path) -> tuple[StageNote, ...]:
    """The notes of an ingested run folder (none when it has no notes file)."""
    path = run_folder / NOTES_FILE
    return load_notes(path.read_text()) if path.is_file() else ()
