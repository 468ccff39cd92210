"""Progress of a long command on stderr: a bar on a terminal, a plain line every ~10 % in a log."""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import click


#: an estimate beyond this is said once in words, with what to do (the bar's or the line's ETA alone is easy to misread)
TOO_LONG_S = 24 * 3600


def duration(seconds: float) -> str:
    """'45 s', '12 min', '3.5 h', '4.2 days', '96,000 years'."""
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            value = seconds / size
            return f"{value:,.0f} {unit}" if value >= 100 else f"{value:.1f} {unit}"
    return f"{seconds:.0f} s"


class Progress:
    """A progress bar with ETA on a terminal; a plain line every ~10 % otherwise (logs, CI). An estimate of more
    than a day is said once in words, with ``hint`` (what to change)."""

    def __init__(self, total: int, label: str, *, quiet: bool = False, hint: str = ""):
        self.total = max(int(total), 1)
        self.label = label
        self.quiet = quiet
        self.tty = not quiet and sys.stderr.isatty()
        self.done = 0
        self.next_mark = 0
        self.start = time.monotonic()
        self.hint = hint
        self.warned = False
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
        elapsed = time.monotonic() - self.start
        eta = elapsed / self.done * (self.total - self.done) if self.done else math.nan
        if not self.warned and elapsed >= 1.0 and eta > TOO_LONG_S:
            self.warned = True
            click.echo(f"\n{self.label}: at this pace the rest takes about {duration(eta)}; stop it with Ctrl-C"
                       f"{'; ' + self.hint if self.hint else ''}", err=True)
        if self._bar is not None:
            self._bar.update(n, text)
            return
        if self.done >= self.next_mark or self.done == self.total:
            click.echo(
                f"{self.label}: {self.done}/{self.total} {text} elapsed {elapsed:.0f}s eta {eta:.0f}s", err=True
            )
            self.next_mark = self.done + max(1, self.total // 10)
