"""``python -m labtool.cli``: the same as the ``labtool`` command."""

from . import main

main()
