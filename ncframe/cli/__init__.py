"""The ``ncframe`` command. Only this package turns :class:`NcframeError` into click errors."""

from __future__ import annotations

import errno
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import click

from .. import __version__
from ..errors import NcframeError


class Terminated(BaseException):
    """SIGTERM (a plain ``kill``, ``timeout``), raised so that commands unwind as after Ctrl-C.

    A BaseException but not a SystemExit: a stage's plugin may call ``sys.exit``, which is reported as
    that stage failing, while this is the user stopping the command.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(f"terminated by signal {signum}")
        self.exit_code = 128 + signum


@contextmanager
def terminate_unwinds() -> Iterator[None]:
    """While inside, SIGTERM raises :class:`Terminated` (main thread only; elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise Terminated(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def out_folder(ctx: click.Context, param: click.Parameter, value: str | None) -> Path | None:
    """Callback of an ``--out`` option (given as text): an empty value is refused, not read as the current
    folder (an unset shell variable would otherwise write a run where the command was typed)."""
    if value is None:
        return None
    if not value.strip():
        raise click.BadParameter("is empty; give a folder (is a shell variable unset?)")
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise click.BadParameter(f"{value} is a file, not a folder; choose another --out")
    return path


#: what a full disk, a read-only or immutable folder or missing permissions raise: the user's to fix
_STORAGE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM}


class NcframeGroup(click.Group):
    """A click group that reports ncframe's own errors as one clean line, not a traceback."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except NcframeError as exc:
            raise click.ClickException(str(exc)) from exc
        except OSError as exc:  # a full disk, a read-only or immutable folder: what to fix, not a traceback
            if exc.errno not in _STORAGE_ERRNOS:  # a plugin's bug, a missing file, a broken pipe: as before
                raise
            where = f" {exc.filename}" if exc.filename else ""
            raise click.ClickException(
                f"could not read or write{where}: {exc.strerror or exc}. Whatever was finished before is kept: free "
                "space, make the folder writable or fix the path, then run the same command again (a pipeline or a "
                "lineage resumes)") from exc
        except Terminated as exc:
            click.echo(f"ncframe: {exc}", err=True)
            ctx.exit(exc.exit_code)
        except KeyboardInterrupt:  # Ctrl-C: the shell's convention, 128 + SIGINT, as `ncframe pipeline` exits
            click.echo("ncframe: interrupted (Ctrl-C)", err=True)
            ctx.exit(130)


@click.group(cls=NcframeGroup)
@click.version_option(__version__, prog_name="ncframe")
def main() -> None:
    """Grow neural-network topologies and reproduce the racecar experiments."""


def _add_commands() -> None:
    from . import complexity_cmd, pipeline_cmd, plugins_cmd, report_cmd, run_cmd, simulate_cmd, view_cmd

    for module in (plugins_cmd, run_cmd, pipeline_cmd, complexity_cmd, report_cmd, view_cmd, simulate_cmd):
        main.add_command(module.command)


_add_commands()
