"""`python -m mjspace`: the `mjspace` command (for an environment whose scripts are not on PATH)."""

import sys

from .cli.commands import main

sys.exit(main())
