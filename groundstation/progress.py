"""Progress on stderr for long work (tqdm): a count of jobs, or named stages with a live clock.

Both are no-ops when disabled: the CLI enables them only when stderr is a terminal and neither
``--quiet`` nor ``-q`` was given (:func:`groundstation.commands._args.progress_enabled`), so logs
and pipes get the log lines alone.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any


@contextlib.contextmanager
def progress_bar(total: int, enabled: bool, desc: str, unit: str = "job") -> Iterator[Callable[[], None]]:
    """A tqdm bar on stderr (rate and estimate); yields its one-step ``tick``; a no-op when disabled."""
    if not enabled:
        yield lambda: None
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True) as bar:
        yield lambda: bar.update(1)


class StageBar:
    """A bar over named stages of one long computation (``with bar.stage("fit"): ...``).

    Stages take seconds each, so the bar is redrawn twice a second from a daemon thread: the elapsed
    time moves while a stage runs, and the estimate is the mean time of the stages done so far.
    """

    def __init__(self, stages: Sequence[str], enabled: bool, desc: str) -> None:
        self.stages = tuple(stages)
        self.enabled = enabled
        self.desc = desc
        self._bar: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> StageBar:
        if self.enabled:
            from tqdm import tqdm

            self._bar = tqdm(
                total=len(self.stages), desc=self.desc, unit="stage", file=sys.stderr, dynamic_ncols=True
            )
            self._thread = threading.Thread(target=self._refresh, name="progress", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._bar is not None:
            self._bar.close()

    def _refresh(self) -> None:
        while not self._stop.wait(0.5):
            bar = self._bar
            if bar is not None:
                bar.refresh()

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        if name not in self.stages:
            raise ValueError(f"stage {name!r}: expected one of {self.stages}")
        if self._bar is not None:
            self._bar.set_postfix_str(name, refresh=True)
        yield
        if self._bar is not None:
            self._bar.update(1)
