"""shearjam.sweep (under construction)."""
