"""``ncframe complexity NETWORK.json``: size, integration and neural complexity of a saved network."""

from __future__ import annotations

import json
import math

import click

from ..complexity import (
    DEFAULT_SAMPLES,
    DEFAULT_WEIGHT,
    integration,
    neural_complexity,
    trusted_covariance,
)
from ..errors import ComplexityError
from ..network import Network
from .progress import Progress


#: Networks from this size on show their progress (on stderr): smaller ones finish in a few seconds.
PROGRESS_FROM_N = 60


@click.command("complexity", short_help="Neural complexity C_N (and n, I(X)) of a network JSON file.")
@click.argument("network_file", metavar="NETWORK.json", type=click.Path(dir_okay=False))
@click.option(
    "--weight",
    type=float,
    default=DEFAULT_WEIGHT,
    show_default=True,
    help="Constant weight given to every enabled connection in the covariance model.",
)
@click.option(
    "--method",
    type=click.Choice(["auto", "exact", "sampled"]),
    default="auto",
    show_default=True,
    help="Exact enumeration of all subsets, random subsets, or exact up to a size limit.",
)
@click.option(
    "--samples",
    type=int,
    default=DEFAULT_SAMPLES,
    show_default=True,
    help="Random subsets per subset size (sampled method).",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the sampled method.")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def command(network_file: str, weight: float, method: str, samples: int, seed: int, as_json: bool) -> None:
    """Print the number of neurons n, the integration I(X) and the neural complexity C_N, in nats."""
    network = Network.load(network_file)
    n = len(network.neurons)
    try:
        cov = trusted_covariance(network.adjacency(), weight)
        i_x = integration(cov)
        shown = n >= PROGRESS_FROM_N and method != "exact"  # on stderr: stdout keeps only the result (--json)
        # A subset of k neurons costs about k^3 (its Cholesky factor): the progress counts that, so its ETA holds;
        # outside a terminal (a log) it is a line every ~10 %.
        hint = (f"--samples {max(1, samples // 10)} takes about a tenth of the time (the standard error grows as "
                "1 / sqrt(samples))" if method != "exact" else "")
        with Progress(sum(k**3 for k in range(2, n)), f"C_N of {n} neurons, subset sizes", quiet=not shown,
                      hint=hint) as bar:
            c_n = neural_complexity(cov, method, samples=samples, seed=seed,  # type: ignore[arg-type]
                                    progress=lambda done, total: bar.advance((done + 1) ** 3, f"size {done + 1}"))
    except ComplexityError as exc:  # e.g. a recurrent network at too large a weight: say which file
        raise ComplexityError(f"{network_file}: {exc}") from None
    except MemoryError:
        raise ComplexityError(f"{network_file}: {n} neurons: the {n} x {n} covariance and its factors need about "
                              f"{4 * 8 * n * n / 2**30:.1f} GiB, more than this machine could allocate; C_N of a "
                              "network this size is out of reach here") from None
    doc = {
        "file": network_file,
        "n": n,
        "connections": len(network.enabled_connections),
        "weight": weight,
        "integration": i_x,
        "complexity": float(c_n),
        "stderr": c_n.stderr,
        "method": c_n.method,
        "samples": c_n.samples,
        "units": "nats",
    }
    if as_json:
        click.echo(json.dumps(doc, indent=2))
        return
    click.echo(f"n     {doc['n']}  ({doc['connections']} enabled connections, weight {weight:g})")
    click.echo(f"I(X)  {i_x:.6f} nats")
    if c_n.method == "sampled" and all(math.comb(n, k) <= samples for k in range(1, n)):
        click.echo(f"C_N   {float(c_n):.6f} nats (sampled, but no subset size has more than {samples} subsets, "
                   "so every one was computed: exact)")
    elif c_n.method == "sampled":
        click.echo(f"C_N   {float(c_n):.6f} +/- {c_n.stderr:.6f} nats (sampled, {c_n.samples} subsets per size)")
    else:
        click.echo(f"C_N   {float(c_n):.6f} nats (exact)")
