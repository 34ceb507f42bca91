"""shearjam.analysis (under construction)."""
