"""The bottom layer: exception classes, the range checker and the registry type.

Everything else in vlab may import from here; this package imports nothing of vlab's and
nothing heavier than the standard library, so the command line can load it at start-up.
"""
