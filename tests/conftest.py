"""Test-session settings: one torch/OpenMP thread per process and passive OpenMP waits.

The suite's networks are tiny, so threads only add synchronisation; and a spinning OpenMP pool slows a
2-core machine 20–100× whenever another process (a collection worker, a parallel job) holds a core. Set
before torch is imported anywhere; subprocesses (collection workers) inherit the environment.
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("FBC_NO_PROGRESS", "1")


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def tiny_maze_registry(tmp_path_factory):
    """A registry holding a small real maze dataset (2 random episodes, actions held 1–30 steps) and a tiny FB
    model trained on it for 30 steps — the engine's own collect and pretrain. Shared by the whole session:
    treat it as read-only and copy it (``shutil.copytree``) before writing into it."""
    from fbconstrain.data.collect import CollectSpec, collect
    from fbconstrain.fb.spec import resolve_spec
    from fbconstrain.fb.train import pretrain
    from fbconstrain.registry import Registry

    path = tmp_path_factory.mktemp("tiny_maze_registry")
    reg = Registry(path)
    collect(reg, CollectSpec(domain="maze", agent="random", episodes=2, seed=0, workers=1, hold=(1, 30)))
    spec = resolve_spec("point_mass_maze", preset="tiny", overrides={"device": "cpu", "steps": 30})
    pretrain(reg, "maze", spec)
    return path
