"""``python -m gcs.cli``: the same as the ``delaygcs`` command."""

import sys

from gcs.cli.main import main

sys.exit(main())
