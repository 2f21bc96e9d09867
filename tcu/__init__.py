"""tcu package."""
