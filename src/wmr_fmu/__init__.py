"""wmr-fmu: an adaptive visually servoed wheeled mobile robot as FMI 2.0 co-simulation FMUs."""

__version__ = "0.1.0"
