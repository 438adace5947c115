"""skyhold.mcu_bridge service."""
