"""``python -m pipeline.fault``: see :mod:`pipeline.fault.driver`."""

import sys

from pipeline.fault.driver import main

sys.exit(main())
