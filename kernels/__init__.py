"""Warp kernels of warpfibre (installed as ``warpfibre.kernels``).

Kernels know nothing of files, scenes or solvers: they take arrays and
return arrays. ``beam`` holds the one definition of the beam element.
"""
