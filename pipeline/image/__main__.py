"""``python -m pipeline.image``: see :func:`pipeline.image.driver.main`."""

from pipeline.image.driver import main

raise SystemExit(main())
