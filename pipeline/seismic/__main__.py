"""``python -m pipeline.seismic``: see :mod:`pipeline.seismic.driver`."""

from pipeline.seismic.driver import main

raise SystemExit(main())
