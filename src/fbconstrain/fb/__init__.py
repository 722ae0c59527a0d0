"""FB pretraining: networks, losses (docs/design.md B2), one update step, the training loop and HDF5 checkpoints.

Import the heavy pieces from their modules (``fbconstrain.fb.train``, ``fbconstrain.fb.checkpoint``); this
package namespace re-exports the main names lazily so that ``import fbconstrain.fb`` stays cheap.
"""

from __future__ import annotations

from typing import Any

_EXPORTS = {
    "FBModel": "fbconstrain.fb.model",
    "FBAgent": "fbconstrain.fb.agent",
    "PretrainSpec": "fbconstrain.fb.spec",
    "resolve_spec": "fbconstrain.fb.spec",
    "make_spec": "fbconstrain.fb.spec",
    "train": "fbconstrain.fb.train",
    "pretrain": "fbconstrain.fb.train",
    "resume": "fbconstrain.fb.train",
    "TrainResult": "fbconstrain.fb.train",
    "load_model": "fbconstrain.fb.checkpoint",
    "load_checkpoint": "fbconstrain.fb.checkpoint",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'fbconstrain.fb' has no attribute {name!r}")
