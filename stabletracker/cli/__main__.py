from stabletracker.cli import main

raise SystemExit(main())
