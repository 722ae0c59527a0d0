"""The ``fbc`` command line: thin wrappers that parse, validate into a spec, call the engine and render."""
