from safediff.cli import main

raise SystemExit(main())
