"""The BLF reader reports its progress through the file: increasing, ending at the file size."""

from __future__ import annotations

from pathlib import Path

import can

from ingest.can import blf


def _write_blf(path: Path, frames: int) -> None:
    with can.BLFWriter(str(path)) as writer:
        for i in range(frames):
            writer.on_message_received(
                can.Message(
                    timestamp=1.7e9 + i * 1e-3, arbitration_id=0x100 + i % 7, data=bytes([i % 256] * 8)
                )
            )


def test_progress_increases_through_the_containers_and_ends_at_the_file_size(tmp_path, monkeypatch):
    path = tmp_path / "bus.blf"
    _write_blf(path, 20_000)
    monkeypatch.setattr(blf, "_BATCH_BYTES", 64 * 1024)  # several batches from a small file
    seen: list[tuple[float, float]] = []
    tables = list(blf.read_blf(path, lambda _: None, progress=lambda done, total: seen.append((done, total))))
    assert sum(t.num_rows for t in tables) == 20_000
    size = path.stat().st_size
    assert len(seen) >= 4
    assert all(total == size for _, total in seen)
    done = [d for d, _ in seen]
    assert done == sorted(done) and 0 < done[0] < size and done[-1] == size


def test_without_a_progress_callback_the_frames_are_the_same(tmp_path):
    path = tmp_path / "bus.blf"
    _write_blf(path, 500)
    quiet = list(blf.read_blf(path, lambda _: None))
    counted = list(blf.read_blf(path, lambda _: None, progress=lambda d, t: None))
    assert [t.to_pylist() for t in quiet] == [t.to_pylist() for t in counted]
