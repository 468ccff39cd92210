"""``ncframe view FILE.rrd``: open a recording in the Rerun viewer (the ``rerun`` binary from rerun-sdk)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import click


RRD_MAGIC = b"RRF"  # every .rrd file starts with "RRF" and a format digit (0.41 writes "RRF2")
STARTUP_CHECK_S = 3.0  # how long `ncframe view` watches the viewer start before saying it opened


def has_display() -> bool:
    """A GUI can open here: an X11 or Wayland display on Linux; macOS and Windows always have one."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_executable() -> str | None:
    """The ``rerun`` executable installed with rerun-sdk: beside this Python first, then on PATH."""
    beside = Path(sys.executable).with_name("rerun.exe" if sys.platform == "win32" else "rerun")
    if beside.is_file():
        return str(beside)
    return shutil.which("rerun")


def elsewhere_hint(path: Path) -> str:
    return (f"to look at it elsewhere, copy {path} to a machine with a screen and run `rerun {path.name}` there "
            "(installed with `pip install rerun-sdk==0.41.*`); or, on this machine, `rerun --serve-web "
            f"{path}` serves a web viewer: open http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy "
            "in a browser (from another machine, forward both ports, 9090 and 9876); for a picture without a display, "
            f"the source tree's `tools/viewer_screenshot.sh {path} out.png` renders it headlessly (software Vulkan)")


def _check_readable(path: Path) -> None:
    """Read every message of the file: one cut short keeps its header, and the viewer would then open on
    nothing (its error only in its own log)."""
    from ..racecar.recording import read_fully

    try:
        read_fully(path)
    except Exception as exc:  # rerun raises its own types (and ValueError) for a damaged stream
        raise click.ClickException(f"{path} is a damaged Rerun recording ({exc}); was it cut short (a copy "
                                   "or a run that stopped while writing)? Write it again: `ncframe report DIR` "
                                   "rewrites DIR/routes/, `ncframe simulate ... --record` a single drive") from None


@click.command("view", short_help="Open a Rerun recording (.rrd) in the viewer.")
@click.argument("path", metavar="FILE.rrd", type=click.Path(path_type=Path))
@click.option("--wait/--no-wait", default=False, show_default=True,
              help="Wait until the viewer window is closed instead of returning at once.")
def command(path: Path, wait: bool) -> None:
    """Open FILE.rrd (e.g. one of DIR/routes/*.rrd) in the Rerun viewer."""
    if path.is_dir():
        raise click.ClickException(f"{path} is a folder; give one recording in it, e.g. {path}/routes/*.rrd or "
                                   f"{path}/*.rrd")
    if not path.is_file():
        raise click.ClickException(f"{path} does not exist; recordings are written by `ncframe report DIR` "
                                   "into DIR/routes/, and by `ncframe simulate ... --record FILE.rrd`")
    if path.suffix != ".rrd":
        raise click.ClickException(f"{path} is not a Rerun recording (.rrd)")
    with path.open("rb") as handle:
        if not handle.read(3) == RRD_MAGIC:  # the viewer would open and show an error, or nothing
            raise click.ClickException(f"{path} is named .rrd but is not a Rerun recording (it does not start "
                                       "with Rerun's file header); was it written by something else, or cut short?")
    _check_readable(path)
    if not has_display():
        click.echo(f"no display here ($DISPLAY and $WAYLAND_DISPLAY are unset), so the viewer cannot open; "
                   f"{elsewhere_hint(path)}", err=True)
        sys.exit(2)
    exe = viewer_executable()
    if exe is None:
        raise click.ClickException("the Rerun viewer is not installed: `pip install rerun-sdk==0.41.*`, "
                                   f"then `rerun {path}`")
    try:
        process = subprocess.Popen([exe, str(path)], start_new_session=not wait)
    except OSError as exc:
        raise click.ClickException(f"could not start the Rerun viewer {exe}: {exc}; {elsewhere_hint(path)}") from None
    if wait:
        rc = process.wait()
        if rc != 0:
            raise click.ClickException(f"the Rerun viewer exited with status {rc}")
        return
    try:  # a viewer that cannot open its window (a display set but not reachable) exits at once
        rc = process.wait(timeout=STARTUP_CHECK_S)
    except subprocess.TimeoutExpired:
        click.echo(f"opened {path} in the Rerun viewer (pid {process.pid})")
        return
    if rc != 0:
        raise click.ClickException(f"the Rerun viewer exited at once with status {rc} (its message is above; a "
                                   f"display that is set but cannot be reached says 'Failed to open connection "
                                   f"to X server'); {elsewhere_hint(path)}")
    click.echo(f"handed {path} to the Rerun viewer")
