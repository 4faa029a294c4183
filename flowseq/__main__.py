"""``python -m flowseq ...`` runs the command line, like the ``flowseq`` script."""

from __future__ import annotations

import sys

from .cli import main

sys.exit(main())
