"""``python -m sgdt.cli``: the same as the ``sgdt`` command."""

import sys

from sgdt.cli import main

sys.exit(main())
