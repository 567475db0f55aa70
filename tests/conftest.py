"""Shared fixtures: the shipped model and the test models in ``tests/models``."""

from __future__ import annotations

from pathlib import Path

import mujoco
import pytest

from arm4dof.assets import load_model

MODELS_DIR = Path(__file__).resolve().parent / "models"


@pytest.fixture(scope="module")
def arm() -> mujoco.MjModel:
    """The shipped 4-DOF arm, compiled once per test module."""
    return load_model()


@pytest.fixture(scope="module")
def planar3() -> mujoco.MjModel:
    """A planar 3-link hinge arm (0.5 m, 1 kg links) with the arm's dcmotors and a tip site."""
    return load_model(MODELS_DIR / "planar3.xml")


@pytest.fixture(scope="module")
def arm7() -> mujoco.MjModel:
    """A 7-DOF hinge arm with the arm's dcmotors and a tip site."""
    return load_model(MODELS_DIR / "arm7.xml")


def wrapped_keyboard_interrupt() -> SystemError:
    """A ``SystemError`` whose cause is a ``KeyboardInterrupt``, as a signal inside a kernel call leaves it."""
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as inner:
            raise SystemError("returned a result with an exception set") from inner
    except SystemError as exc:
        return exc


@pytest.fixture
def wrapped_interrupt() -> SystemError:
    """:func:`wrapped_keyboard_interrupt`, as a fixture."""
    return wrapped_keyboard_interrupt()

