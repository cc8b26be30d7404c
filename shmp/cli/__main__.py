from shmp.cli import main

raise SystemExit(main())
