"""Training: the compiled loop (``trainer``), evaluation, curriculum diagnostics, device placement,
the driver of a run (chunks, evaluations, stop signals), restoring a run, the benchmark and the
compilation cache."""
