from pipeline.report.build import main

raise SystemExit(main())
