"""``python -m irujax`` is the ``irujax`` command."""

import sys

from irujax.cli import main

sys.exit(main())
