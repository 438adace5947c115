"""`python -m skyhold.mcu_bridge`."""

from skyhold.mcu_bridge.cli import main

raise SystemExit(main())
