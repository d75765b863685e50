from tcmdp.cli import main

raise SystemExit(main())
