"""``python -m validation.cli``: the same as the ``fastslam-bench`` command."""

import sys

from validation.cli import main

sys.exit(main())
