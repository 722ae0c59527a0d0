"""fbconstrain: zero-shot constrained RL with forward-backward (FB) representations."""

__version__ = "0.1.0"

import os as _os

# Headless by default: nothing in fbconstrain renders, and probing for a display only prints warnings.
_os.environ.setdefault("MUJOCO_GL", "disable")
