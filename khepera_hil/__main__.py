"""``python -m khepera_hil`` is the ``khepera-hil`` command."""

import sys

from khepera_hil.cli import main

sys.exit(main())
