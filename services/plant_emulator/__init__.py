"""skyhold.plant_emulator service."""
