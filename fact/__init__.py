"""FACT: multinomial misalignment classification for registered lidar scan pairs."""

__version__ = "0.1.0"
