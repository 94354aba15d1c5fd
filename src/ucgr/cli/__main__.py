"""``python -m ucgr.cli``: the command line."""

from ucgr.cli import main

main()
