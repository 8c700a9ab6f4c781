"""wall_sensor package."""
