"""`python -m skyhold` is the `skyhold` command."""

from skyhold.cli import main

raise SystemExit(main())
