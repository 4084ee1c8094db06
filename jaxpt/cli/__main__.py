"""``python -m jaxpt.cli``: the same as the ``jaxpt`` command."""

import sys

from jaxpt.cli import main

sys.exit(main())
