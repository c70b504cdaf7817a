"""``python -m pdfbench``: the ``pdfbench`` command (see :mod:`pdfbench.cli`)."""

import sys

from .cli import main

sys.exit(main())
