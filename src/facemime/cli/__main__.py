"""``python -m facemime.cli``: the same as the ``facemime`` command."""

import sys

from . import main

sys.exit(main())
