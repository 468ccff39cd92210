"""Where the files that ship beside the package live: the pipeline definitions and the paper's Table 1.

They are kept at the top of the checkout (``pipelines/``, ``data/paper_table1.csv``) where a reader finds them,
and a wheel carries copies in ``ncframe/_shipped/`` (``setup.py`` copies them at build time), so that
``pip install .`` or a wheel works as well as an editable install. Running from the checkout, its own files
are used: an edit to ``pipelines/table1.toml`` counts at once.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
CHECKOUT = PACKAGE.parent
#: The folder inside the installed package that holds the copies (layout as in the checkout).
SHIPPED_IN_PACKAGE = PACKAGE / "_shipped"
#: What a wheel carries, relative to the checkout (and to :data:`SHIPPED_IN_PACKAGE`).
SHIPPED = ("pipelines/*.toml", "data/paper_table1.csv")


def running_from_checkout() -> bool:
    """Whether ``ncframe`` is imported from its source checkout (an editable install, or a clone on the path)."""
    return (CHECKOUT / "pyproject.toml").is_file() and (CHECKOUT / "pipelines").is_dir()


def shipped_path(relative: str) -> Path:
    """``relative`` (e.g. ``"pipelines"``) in the checkout when running from one, else in the installed copy."""
    return (CHECKOUT if running_from_checkout() else SHIPPED_IN_PACKAGE) / relative
