"""``python -m jaxforce.cli``: the ``jaxforce`` command (the device scripts call it this way)."""

import sys

from jaxforce.cli.main import main

sys.exit(main())
