"""`python -m skyhold.plant_emulator`."""

from skyhold.plant_emulator.cli import main

raise SystemExit(main())
