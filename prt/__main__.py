"""``python -m prt``: the same command line as the ``prt`` script (:mod:`prt.cli`)."""

import sys

from prt.cli import main

sys.exit(main())
