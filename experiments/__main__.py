"""``python -m arm4dof.experiments`` runs the ``arm4dof`` command line."""

from arm4dof.experiments.cli import script_main

script_main()
