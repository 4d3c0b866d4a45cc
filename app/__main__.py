"""``python -m app ...`` is the ``col`` command."""

import sys

from app.cli import main

sys.exit(main())
