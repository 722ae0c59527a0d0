"""What a stored model's header says about its training, without torch: finished or not, how far, which method.

:func:`is_finished` is the one rule for what may be a default model (an interrupted or step-0 run never is);
:mod:`fbconstrain.fb.checkpoint` re-exports these, and torch-free callers (the report) import them from here.
"""

from __future__ import annotations

from fbconstrain.registry import Entry


def is_finished(entry: Entry) -> bool:
    """Whether a model has trained all its steps: the one rule for what may be picked as a default model.

    An unfinished run (``meta.finished`` false, or ``step`` < ``steps``: interrupted, still training, or resumed
    to more steps and stopped before them) and a step-0 checkpoint are used only when named by id. An object
    with no training record (``step`` absent) counts as finished.
    """
    m = entry.meta
    if m.get("finished") is False:
        return False
    if "step" not in m:
        return True
    step = int(m.get("step") or 0)
    return step > 0 and step >= int(m.get("steps") or step)


def training_progress(entry: Entry) -> str:
    """``step 629 of 30000`` (or ``step 629``) of a model's last checkpoint, for messages."""
    step, steps = int(entry.meta.get("step") or 0), entry.meta.get("steps")
    return f"step {step} of {int(steps)}" if steps is not None else f"step {step}"


def model_method(entry: Entry) -> str:
    """``fb`` or ``crl-fb``: the method a model was trained with (its spec's ``method``; older specs have none: FB)."""
    return str((entry.spec or {}).get("method") or (entry.meta.get("arch") or {}).get("method") or "fb")
