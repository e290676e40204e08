"""A tqdm progress bar that honours SLODPY_NO_PROGRESS and quiet terminals."""

from __future__ import annotations

import contextlib

from slodpy import _validate as V


class _Null:
    def update(self, n=1):
        pass


@contextlib.contextmanager
def bar(total: int, desc: str, progress: bool | None = None):
    """A progress bar over ``total`` units (a no-op when ``progress`` is false).

    ``progress=None`` shows it on a terminal unless SLODPY_NO_PROGRESS is set.
    """
    if not V.show_progress(progress):
        yield _Null()
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, leave=False) as pb:
        yield pb
