"""The simulation core: one closed loop (the rollout) over a stepper, with sinks as outputs."""
