"""skyhold.supervisor service."""
