"""``python -m mghdata.cli``: the ``mghdata`` command."""

from mghdata.cli import main

main()
