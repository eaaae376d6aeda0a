"""`python -m rctad ...` (what torchrun launches) is the same as the `rctad` command."""
from rctad.cli.app import main

main()
