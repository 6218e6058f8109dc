"""Write a file under a temporary name next to its destination, then move it into place.

A reader never sees a half-written file at the final path: the data goes to a hidden temporary
file in the same directory (same file system, so :func:`os.replace` is atomic), which replaces the
final path only once the writer has finished. On any error the temporary file is removed.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from datasets.errors import WriterError


def temporary_sibling(final: Path) -> Path:
    """A fresh, not yet existing path in ``final``'s directory with the same suffix.

    The suffix is kept because some libraries derive the format from it (asammdf forces ``.mf4``).
    """
    return final.with_name(f".{final.stem}.{uuid.uuid4().hex}.tmp{final.suffix}")


@contextmanager
def atomic_path(final: Path | str) -> Iterator[Path]:
    """Yield a temporary path to write to; on success it is moved onto ``final``.

    The yielded path does not exist yet (some writers refuse to open an existing file). If the
    body raises, the temporary file is deleted and the error re-raised; errors other than
    :class:`WriterError` (``Exception`` subclasses only) become a :class:`WriterError` naming
    ``final``.
    """
    final = Path(final)
    tmp = temporary_sibling(final)
    try:
        yield tmp
        if not tmp.is_file():
            raise WriterError(final, "the writer produced no file")
        os.replace(tmp, final)
    except WriterError:
        tmp.unlink(missing_ok=True)
        raise
    except Exception as exc:
        tmp.unlink(missing_ok=True)
        raise WriterError(final, f"{type(exc).__name__}: {exc}") from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
