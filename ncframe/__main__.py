"""``python -m ncframe`` is the ``ncframe`` command."""

from .cli import main

main()
