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
