"""shearjam.simulate (under construction)."""
