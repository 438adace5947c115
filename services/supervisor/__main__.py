"""`python -m skyhold.supervisor`."""

from skyhold.supervisor.cli import main

raise SystemExit(main())
