"""Example campaign specs (``arm4dof campaign experiments/specs/NAME.toml``), shipped as package data."""
