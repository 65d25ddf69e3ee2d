"""lifelong-manip: online object model reconstruction and reuse for lifelong manipulation."""

__version__ = "0.1.0"
