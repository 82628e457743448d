"""``python -m fqjax ...`` is the ``fqjax`` command line (:mod:`fqjax.app.cli`)."""
import sys

from fqjax.app.cli import main

if __name__ == "__main__":
    sys.exit(main())
