"""DEM fault formation to seismic models, over many statistical realizations."""

__version__ = "0.1.0"
