"""Grids of experiments (``fbc sweep``): tasks × methods × budgets × seeds, or domains × seeds of pretraining.

:mod:`.grid` validates a sweep spec and expands it into cells, :mod:`.plan` matches cells against what the
registry already holds (resumable: a stored cell is skipped), :mod:`.cells` runs one cell in a worker and
:mod:`.backends` runs many on a local process pool or on Ray. The layer sits above inference (docs/design.md A).
"""
