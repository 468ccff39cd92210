"""``ncframe plugins``: every registered class with its source, and broken plugins marked."""

from __future__ import annotations

import json

import click

from ..plugins import registry


@click.command("plugins", short_help="List every registered plugin, and broken ones.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
@click.option("--strict", is_flag=True, help="Exit with status 1 when a plugin is broken (for CI).")
def command(as_json: bool, strict: bool) -> None:
    """List growth strategies, simulators, trainers and executors, and where each comes from."""
    reg = registry()
    rows = [
        {
            "kind": e.kind,
            "name": e.name,
            "distribution": e.distribution,
            "version": e.version,
            "description": e.description,
            "status": "ok",
        }
        for e in reg.all_entries()
    ]
    broken = [
        {"plugin": b.plugin, "distribution": b.distribution, "version": b.version, "error": b.error}
        for b in reg.broken
    ]
    if as_json:
        click.echo(json.dumps({"plugins": rows, "broken": broken}, indent=2))
        _exit_if_broken(strict, broken)
        return
    headers = ("kind", "name", "distribution", "version", "description")
    table = [headers] + [tuple(r[h] for h in headers) for r in rows]
    widths = [max(len(str(row[i])) for row in table) for i in range(len(headers) - 1)]
    for row in table:
        cells = [str(c).ljust(w) for c, w in zip(row, widths)] + [str(row[-1])]
        click.echo("  ".join(cells).rstrip())
    for b in broken:
        click.secho(f"BROKEN  {b['plugin']} ({b['distribution']} {b['version']}): {b['error']}", fg="red", err=True)
    _exit_if_broken(strict, broken)


def _exit_if_broken(strict: bool, broken: list) -> None:
    if strict and broken:
        raise SystemExit(1)
