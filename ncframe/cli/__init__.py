"""The ``ncframe`` command. Only this package turns :class:`NcframeError` into click errors."""

from __future__ import annotations

import click

from .. import __version__
from ..errors import NcframeError


class NcframeGroup(click.Group):
    """A click group that reports ncframe's own errors as one clean line, not a traceback."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except NcframeError as exc:
            raise click.ClickException(str(exc)) from exc


@click.group(cls=NcframeGroup)
@click.version_option(__version__, prog_name="ncframe")
def main() -> None:
    """Grow neural-network topologies and reproduce the racecar experiments."""


def _add_commands() -> None:
    from . import complexity_cmd, pipeline_cmd, plugins_cmd, report_cmd, run_cmd, simulate_cmd, view_cmd

    for module in (plugins_cmd, run_cmd, pipeline_cmd, complexity_cmd, report_cmd, view_cmd, simulate_cmd):
        main.add_command(module.command)


_add_commands()
