"""``python -m khepera_hil`` is the ``khepera-hil`` command."""

from khepera_hil.cli import console

console()
