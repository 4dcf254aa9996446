from pipeline.calibrate.driver import main

raise SystemExit(main())
