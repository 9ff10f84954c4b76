"""``python -m jou_lib …`` runs the ``jou`` command line."""

import sys

from .entry import main

sys.exit(main())
