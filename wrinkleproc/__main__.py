from wrinkleproc.cli import main

raise SystemExit(main())
