"""latpanel: LED panels whose cells sit on maximized-minimum-distance rank-1 lattices."""

__version__ = "0.1.0"
