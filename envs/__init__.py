"""The simulation and everything that reads it.

Subpackages, each with one role:

* :mod:`arm4dof.envs.core`: the closed loop (rollout), its steppers, tasks and sinks.
* :mod:`arm4dof.envs.gym`: the Gymnasium environments built on the rollout.
* :mod:`arm4dof.envs.logs`: MCAP logs (recorder, reader, provenance record).
* :mod:`arm4dof.envs.render`: offscreen rendering and video.
"""
