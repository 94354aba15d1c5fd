"""Sweeps: a grid of cells planned from a suite (``plan``, ``suites``), sized from shapes
(``sizing``), and run by a launcher (``launch``: local processes, Ray, SLURM)."""
