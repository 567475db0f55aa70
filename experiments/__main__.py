"""``python -m experiments`` runs the ``arm4dof`` command line."""

import sys

from arm4dof.experiments.cli import main

sys.exit(main())
