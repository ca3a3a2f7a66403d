"""``python3 -m orchard_hil``: the same CLI as the ``orchard-hil`` console script."""

from orchard_hil.cli import main

main()
