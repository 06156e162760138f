from magfuse.cli import main

raise SystemExit(main())
