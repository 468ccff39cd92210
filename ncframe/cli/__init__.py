"""The ``ncframe`` command. Only this package turns :class:`NcframeError` into click errors."""

from __future__ import annotations

import errno
import importlib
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


#: command name -> its module in this package, imported when the command is run or listed (``ncframe --version``
#: and a command's first moments then need none of the others' imports: numpy, numba, pyarrow, rerun)
COMMANDS = {"plugins": "plugins_cmd", "run": "run_cmd", "pipeline": "pipeline_cmd", "complexity": "complexity_cmd",
            "report": "report_cmd", "view": "view_cmd", "simulate": "simulate_cmd"}


class NcframeGroup(click.Group):
    """A click group that reports ncframe's own errors as one clean line, not a traceback, and imports each
    command's module only when that command is needed."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        try:
            module = importlib.import_module(f".{COMMANDS[cmd_name]}", __name__)
        except KeyboardInterrupt:  # Ctrl-C while the command's libraries load: as during the command itself
            click.echo("ncframe: interrupted (Ctrl-C)", err=True)
            ctx.exit(130)
        return module.command

    def resolve_command(self, ctx: click.Context, args: list[str]):
        try:
            return super().resolve_command(ctx, args)
        except click.NoSuchCommand as exc:  # click suggests from self.commands, empty here: suggest from COMMANDS
            raise click.NoSuchCommand(exc.command_name, possibilities=COMMANDS, ctx=ctx) from None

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

