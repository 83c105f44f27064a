"""``python -m tiltbot_mj``: the ``tiltbot`` command line."""

import sys

from tiltbot_mj.apps.cli import main

if __name__ == "__main__":
    sys.exit(main())
