"""Progress of a long command on stderr: a bar on a terminal, a plain line every ~10 % in a log."""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import click


class Progress:
    """A progress bar with ETA on a terminal; a plain line every ~10 % otherwise (logs, CI)."""

    def __init__(self, total: int, label: str, *, quiet: bool = False):
        self.total = max(int(total), 1)
        self.label = label
        self.quiet = quiet
        self.tty = not quiet and sys.stderr.isatty()
        self.done = 0
        self.next_mark = 0
        self.start = time.monotonic()
        self._bar: Any = None

    def __enter__(self) -> Progress:
        if self.tty:
            self._bar = click.progressbar(
                length=self.total, label=self.label, show_eta=True, show_pos=True,
                item_show_func=lambda text: text, file=sys.stderr,
            )
            self._bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)

    def advance(self, n: int, text: str) -> None:
        n = max(0, min(n, self.total - self.done))
        self.done += n
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.update(n, text)
            return
        if self.done >= self.next_mark or self.done == self.total:
            elapsed = time.monotonic() - self.start
            eta = elapsed / self.done * (self.total - self.done) if self.done else math.nan
            click.echo(
                f"{self.label}: {self.done}/{self.total} {text} elapsed {elapsed:.0f}s eta {eta:.0f}s", err=True
            )
            self.next_mark = self.done + max(1, self.total // 10)
