"""``python -m der``: the same as the ``der`` command."""
from der.cli import console

console()
