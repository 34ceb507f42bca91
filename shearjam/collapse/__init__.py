"""shearjam.collapse (under construction)."""
