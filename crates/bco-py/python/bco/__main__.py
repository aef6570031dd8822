"""``python -m bco``: the ``bco`` command."""

import sys

from _bco_cli import main

sys.exit(main())
