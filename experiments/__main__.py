"""``python -m experiments`` runs the ``arm4dof`` command line."""

import sys

from experiments.cli import main

sys.exit(main())
