"""``python -m jou_lib.cli``: runs ``jou`` (:func:`jou_lib.cli.run.main`)."""

import sys

from .run import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
