"""Geometry: periodic box arithmetic, network generators, inclusion insertion, cleanup, I/O, statistics."""
