"""The engine's progress callback type: ``progress(done, total, info)``; only the CLI turns it into a bar."""

from __future__ import annotations

from typing import Callable

#: Called by long engine work with units done, units in total and a few figures to show (the engine never prints).
ProgressFn = Callable[[int, int, dict], None]
