"""skyhold.vision_pi service."""
