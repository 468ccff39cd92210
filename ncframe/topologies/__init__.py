"""The fixed topologies of the paper, shipped as network JSON files (data, not code paths).

``start`` is Fig. 3 (5 inputs fully connected to 2 outputs); ``benchmark1`` and ``benchmark2``
are Fig. 4's layered nets with 3 and 5 hidden neurons. ``python -m ncframe.topologies``
regenerates the files from :func:`ncframe.network.layered_network` (weights all zero:
the GA draws its own initial weights on a cold start).
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from ..errors import NetworkFormatError
from ..network import Network, layered_network

INPUT_LABELS: tuple[str, ...] = ("front", "left", "right", "speed", "steering")
OUTPUT_LABELS: tuple[str, ...] = ("speed", "steering")

# name -> (hidden layer sizes, description); used only to regenerate the JSON files.
_SPECS: dict[str, tuple[tuple[int, ...], str]] = {
    "start": ((), "the paper's starting network (Fig. 3): 5 inputs fully connected to 2 outputs"),
    "benchmark1": ((3,), "the paper's benchmark network 1 (Fig. 4): one hidden layer of 3 neurons"),
    "benchmark2": ((5,), "the paper's benchmark network 2 (Fig. 4): one hidden layer of 5 neurons"),
}


def topology_names() -> list[str]:
    """Names of the shipped topologies (the JSON files in this package)."""
    folder = resources.files(__name__)
    return sorted(p.name[: -len(".json")] for p in folder.iterdir() if p.name.endswith(".json"))


def load_topology(name_or_path: str | os.PathLike[str]) -> Network:
    """A shipped topology by name (``start``, ``benchmark1``, ``benchmark2``) or a network JSON file."""
    text = str(name_or_path)
    if text in topology_names():
        resource = resources.files(__name__) / f"{text}.json"
        return Network.from_json(resource.read_text(encoding="utf-8"), source=f"topology {text!r}")
    path = Path(text)
    if path.suffix == ".json" or path.exists():
        return Network.load(path)
    raise NetworkFormatError(
        f"unknown topology {text!r}; use one of {', '.join(topology_names())} or the path of a network JSON file"
    )


def build_topology(name: str) -> Network:
    """Build a shipped topology from its spec (what the JSON files were generated with)."""
    hidden, description = _SPECS[name]
    net = layered_network(5, hidden, 2, input_labels=INPUT_LABELS, output_labels=OUTPUT_LABELS)
    return Network(net.neurons, net.connections, metadata={"name": name, "description": description})


def regenerate() -> None:
    folder = Path(__file__).parent
    for name in _SPECS:
        build_topology(name).save(folder / f"{name}.json")
        print(folder / f"{name}.json")
