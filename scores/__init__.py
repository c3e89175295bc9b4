"""scores package."""
