"""``python -m bench.cli``: the `mocapbench` command."""

import sys

from . import main

sys.exit(main())
