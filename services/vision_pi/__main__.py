"""`python -m skyhold.vision_pi`."""

from skyhold.vision_pi.cli import main

raise SystemExit(main())
