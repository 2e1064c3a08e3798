"""``python -m flexform``: the ``flexform`` command without its console script."""

import sys

from flexform.cli.main import main

sys.exit(main())
