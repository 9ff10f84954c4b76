"""``python -m jou_lib …`` runs the ``jou`` command line."""

import sys

from .cli import main

sys.exit(main())
