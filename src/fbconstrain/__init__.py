"""fbconstrain: zero-shot constrained RL with forward-backward (FB) representations."""

__version__ = "0.1.0"

import os as _os

# Headless by default: nothing in fbconstrain renders, and probing for a display only prints warnings.
_os.environ.setdefault("MUJOCO_GL", "disable")
# OpenMP threads that sleep instead of spinning while they wait: as fast alone, much faster beside a busy
# process (docs/pretraining.md, "Throughput"; benchmarks/omp_wait_policy.py). Read when torch loads OpenMP,
# so it is set here, before anything imports torch; set the variable to override.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
