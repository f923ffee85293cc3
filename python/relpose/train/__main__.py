"""``python -m relpose.train``: see :mod:`relpose.train.train`."""

import sys

from relpose.train.train import main

sys.exit(main())
