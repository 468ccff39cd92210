"""``ncframe simulate``: one racecar episode for a saved network or the reference controller."""

from __future__ import annotations

import json
import os
from pathlib import Path

import click

from ..errors import ConfigError, NcframeError


@click.command("simulate", short_help="Drive one racecar episode (optionally record it).")
@click.argument("network", required=False, type=click.Path(dir_okay=False))
@click.option("--reference", is_flag=True, help="Drive the built-in hand-written reference controller.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the episode's noise.")
@click.option("--noise", type=float, default=None, help="Noise amplitude on inputs and outputs (default: the simulator's, 0.05).")
@click.option("--record", "record_path", type=click.Path(dir_okay=False), default=None,
              help="Write a Rerun recording (.rrd) of the track and the car's route.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(network: str | None, reference: bool, seed: int, noise: float | None, record_path: str | None,
            as_json: bool) -> None:
    """Run one controller for one episode; print fitness, sections, laps, time and reason."""
    import numpy as np

    from ..racecar import RacecarSimulator, ReferenceController

    if reference == (network is not None):
        raise ConfigError("give exactly one of NETWORK.json or --reference")
    if record_path is not None:
        _check_record_path(Path(record_path), None if network is None else Path(network))
    sim = RacecarSimulator(**({} if noise is None else {"noise": noise}))
    if reference:
        policy = ReferenceController(size=1)
        controller = "reference"
    else:
        from ..compiled import CompiledNetwork
        from ..network import Network

        net = Network.load(network)
        try:
            sim.check_network(net)
            policy = CompiledNetwork(net).bind(net.parameters())
        except NcframeError as exc:
            raise ConfigError(f"{network}: {exc} (`ncframe simulate` drives the racecar only: a network of another "
                              "task is evaluated by `ncframe run --task NAME` when it trains)") from None
        controller = network
    evaluation = sim.evaluate(policy, seeds=[np.random.SeedSequence(seed)], record=record_path is not None)
    row = {"controller": controller, "seed": seed, "noise": sim.settings()["noise"], **evaluation.row(0)}
    if record_path is not None:
        from ..racecar.recording import episode_summary, write_route_recording
        from ..report.overshoot import lap_index

        trajectory = evaluation.trajectories[0]
        summary = {"controller": controller, "seed": seed, "noise": row["noise"], **episode_summary(row, trajectory)}
        write_route_recording(record_path, trajectory, summary=summary, lap=lap_index(trajectory, sim.track),
                              name=f"{Path(record_path).stem} ({controller}, seed {seed})")
        row["recording"] = record_path
    if as_json:
        click.echo(json.dumps(row, indent=2))
        return
    click.echo(f"fitness   {row['fitness']:.4f}")
    click.echo(f"laps      {row['laps']}")
    click.echo(f"sections  {row['sections']} beyond the full laps (fitness = (sections + 32 x laps) / time)")
    click.echo(f"time      {row['time']:.3f} s (finish time; the limit for a car that did not finish)")
    click.echo(f"reason    {row['reason']}")
    if record_path is not None:
        lasted = trajectory["time"][-1] if len(trajectory["time"]) else 0.0
        click.echo(f"drive     {lasted:.2f} s recorded")
    if record_path is not None:
        click.echo(f"recording {record_path}")


def _check_record_path(path: Path, network: Path | None) -> None:
    """Refuse a recording path that would overwrite something else, or cannot be written, before the episode."""
    if network is not None and path.resolve() == network.resolve():
        raise ConfigError(f"--record {path} is the network file itself; choose another name")
    if path.suffix != ".rrd":
        raise ConfigError(f"--record {path}: a Rerun recording's name must end in .rrd (this also keeps it from "
                          "overwriting another kind of file)")
    folder = path.parent
    if not folder.is_dir():
        raise ConfigError(f"--record {path}: folder {folder} does not exist (or is not a folder); create it first")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"--record {path}: folder {folder} is not writable; choose another place")
