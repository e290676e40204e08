"""A tqdm progress bar that honours SLODPY_NO_PROGRESS and quiet terminals."""

from __future__ import annotations

import contextlib
import os
import sys


class _Null:
    def update(self, n=1):
        pass


@contextlib.contextmanager
def bar(total: int, desc: str, progress: bool | None = None):
    """A progress bar over ``total`` units (a no-op when ``progress`` is false).

    ``progress=None`` shows it on a terminal unless SLODPY_NO_PROGRESS is set.
    """
    if progress is None:
        progress = sys.stderr.isatty() and not os.environ.get("SLODPY_NO_PROGRESS")
    if not progress:
        yield _Null()
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, leave=False) as pb:
        yield pb
