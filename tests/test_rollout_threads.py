"""Rollouts run torch on one intra-op thread (a speed-up, docs/results.md "Inference speed") and it changes no number: the
tiny maze model's calibration trace and fresh-episode figures are the same as with torch's threads untouched."""

import contextlib

import torch

import fbconstrain.evaluate as evaluate
from fbconstrain.evaluate import RolloutPool, one_torch_thread
from fbconstrain.inference.session import Session
from fbconstrain.inference.spec import CalibrateSpec, SessionSpec
from fbconstrain.inference.stages import run_calibrate
from fbconstrain.registry import Registry

TASK = "maze_reach_top_left"


def test_one_thread_inside_the_block_and_the_callers_count_restored():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        seen = []

        def policy(obs):
            seen.append(torch.get_num_threads())
            return obs[:, :2] * 0.0

        RolloutPool(TASK, batch=2).run(policy, 2, seed=0)
        assert set(seen) == {1} and torch.get_num_threads() == 2
        with one_torch_thread():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def _calibration(registry: Registry) -> dict:
    session = Session(registry, TASK, SessionSpec(samples=2000), init_states=16)
    out = run_calibrate(session, CalibrateSpec(budget=60, episodes=4, eval_episodes=2, init_states=16, seed=3))
    return {"trace": out["trace"], "eval": out["eval"], "lambda": out["lambda"]}


def test_the_single_thread_rollouts_give_the_numbers_of_the_default_threads(tiny_maze_registry, tmp_path,
                                                                           monkeypatch):
    import shutil

    root = tmp_path / "reg"
    shutil.copytree(tiny_maze_registry, root)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        fast = _calibration(Registry(root))
        monkeypatch.setattr(evaluate, "one_torch_thread", contextlib.nullcontext)  # torch keeps its 2 threads
        plain = _calibration(Registry(root))
    finally:
        torch.set_num_threads(before)
    assert fast == plain and len(fast["trace"]) == 4
