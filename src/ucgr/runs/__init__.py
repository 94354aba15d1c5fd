"""A run folder: what it writes and when (``folder``), its files read back and the resume rule
(``files``), checkpoints, curriculum frames and the live loggers beside the metrics."""
