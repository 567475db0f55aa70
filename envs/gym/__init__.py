"""Gymnasium environments of arm4dof: ``Arm4DOF-v0``, single and batched (see :mod:`.registration`)."""
