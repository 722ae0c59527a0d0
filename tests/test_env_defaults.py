"""Process-wide defaults that ``import fbconstrain`` sets before torch or MuJoCo load, unless the user set them."""

import os
import subprocess
import sys

PROBE = "import fbconstrain, os; print(os.environ['OMP_WAIT_POLICY'], os.environ['MUJOCO_GL'])"


def _run(extra: dict[str, str]) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "MUJOCO_GL")} | extra
    return subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                          check=True).stdout.split()


def test_openmp_threads_wait_passively_and_rendering_is_off_by_default():
    # PASSIVE: 4.3× the pretraining throughput beside one busy process, the same alone
    # (benchmarks/omp_wait_policy.py, docs/pretraining.md)
    assert _run({}) == ["PASSIVE", "disable"]


def test_the_users_own_settings_win():
    assert _run({"OMP_WAIT_POLICY": "ACTIVE", "MUJOCO_GL": "egl"}) == ["ACTIVE", "egl"]
