"""The Gymnasium ids are registered whichever of ``arm4dof`` and ``gymnasium`` is imported first, and
``import arm4dof`` alone does not import Gymnasium (:mod:`arm4dof.envs.gym.registration`).

Each case runs in a fresh interpreter, since the point is what an import does to ``sys.modules``.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

#: Checks every id against what :func:`register_envs` declares, and makes each of them.
CHECK_IDS = textwrap.dedent("""
    import gymnasium
    from arm4dof.envs.gym.registration import ENV_ID, ENV_ID_V1, V1_MAX_EPISODE_STEPS, _ours
    v0, v1 = gymnasium.spec(ENV_ID), gymnasium.spec(ENV_ID_V1)
    assert v0.entry_point == "arm4dof.envs.gym.arm_env:Arm4DOFEnv", v0
    assert v1.entry_point == "arm4dof.envs.gym.arm_env_v1:Arm4DOFEnvV1", v1
    assert v1.vector_entry_point == "arm4dof.envs.gym.batched:BatchedArm4DOFEnvV1", v1
    assert v1.max_episode_steps == V1_MAX_EPISODE_STEPS and v0.max_episode_steps is None
    assert not any(_ours(f) for f in sys.meta_path), sys.meta_path
    assert type(gymnasium.__spec__.loader).__module__ != "arm4dof.envs.gym.registration"
    assert type(gymnasium.__loader__) is type(gymnasium.__spec__.loader)
    env = gymnasium.make(ENV_ID_V1)
    assert env.reset(seed=0)[0].shape == env.observation_space.shape
    vec = gymnasium.make_vec(ENV_ID_V1, 2)
    assert type(vec).__name__ == "BatchedArm4DOFEnvV1" and vec.reset(seed=0)[0].shape[0] == 2
    print("ok")
""")


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_import_arm4dof_leaves_gymnasium_unimported_and_registers_when_it_comes() -> None:
    """``import arm4dof`` first: no Gymnasium until the user imports it; a ``find_spec`` (an "is it
    installed?" check) imports nothing and does not use up the registration."""
    code = textwrap.dedent("""
        import importlib.util, sys
        import arm4dof
        assert "gymnasium" not in sys.modules, sorted(m for m in sys.modules if m.startswith("gymnasium"))
        assert importlib.util.find_spec("gymnasium") is not None and "gymnasium" not in sys.modules
    """) + CHECK_IDS
    assert _python(code) == "ok"


def test_gymnasium_imported_first_registers_at_once() -> None:
    code = "import sys, gymnasium\nimport arm4dof\nassert 'Arm4DOF-v0' in gymnasium.registry\n" + CHECK_IDS
    assert _python(code) == "ok"


def test_a_namespaced_id_imports_arm4dof() -> None:
    """``gymnasium.make_vec("arm4dof:Arm4DOF-v1")`` with nothing of arm4dof imported (Gymnasium imports it)."""
    code = textwrap.dedent("""
        import sys, gymnasium
        vec = gymnasium.make_vec("arm4dof:Arm4DOF-v1", 2)
        assert "arm4dof" in sys.modules and type(vec).__name__ == "BatchedArm4DOFEnvV1"
    """) + CHECK_IDS
    assert _python(code) == "ok"


def test_a_second_copy_of_the_module_neither_loops_nor_registers_twice() -> None:
    """The same file imported under another name (pytest's root package does that) defers to the first."""
    code = textwrap.dedent("""
        import importlib.util, sys
        import arm4dof
        from arm4dof.envs.gym import registration
        spec = importlib.util.spec_from_file_location("copy_of_registration", registration.__file__)
        copy = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(copy)
        copy.register_when_gymnasium_loads()
        assert sum(map(registration._ours, sys.meta_path)) == 1, sys.meta_path
    """) + CHECK_IDS
    assert _python(code) == "ok"


def test_under_a_hook_that_claims_gymnasium_first_register_envs_registers_the_ids() -> None:
    """An import hook ahead of arm4dof's that finds Gymnasium itself leaves the ids unregistered (documented);
    ``arm4dof.register_envs()`` then registers them."""
    code = textwrap.dedent("""
        import importlib.abc, importlib.machinery, sys
        import arm4dof

        class Claims(importlib.abc.MetaPathFinder):  # what a checker's hook over every package does
            def find_spec(self, name, path, target=None):
                if name.split(".")[0] == "gymnasium":
                    return importlib.machinery.PathFinder.find_spec(name, path, target)
                return None

        sys.meta_path.insert(0, Claims())
        import gymnasium
        assert "Arm4DOF-v1" not in gymnasium.registry
        arm4dof.register_envs()
    """) + CHECK_IDS.replace("assert not any(_ours(f) for f in sys.meta_path), sys.meta_path\n", "")
    assert _python(code) == "ok"
