"""Allow ``python -m fbconstrain``."""

from fbconstrain.cli.app import main

main()
