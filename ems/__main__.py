"""``python -m ems``: the command line (:func:`ems.cli.main`)."""

import sys

from ems.cli import main

sys.exit(main())
