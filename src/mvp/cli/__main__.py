"""`python -m mvp.cli` (e.g. under torchrun): the same as the `mvp` command."""

from mvp.cli import main

main()
