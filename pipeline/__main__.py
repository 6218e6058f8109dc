"""``python -m pipeline`` runs the ``tirepipe`` command line."""

import sys

from pipeline.cli import main

sys.exit(main())
