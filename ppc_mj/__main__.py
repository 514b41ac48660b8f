"""``python -m ppc_mj`` is the ``ppc-mj`` command."""

import sys

from .cli import main

sys.exit(main())
