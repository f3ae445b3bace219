"""``rollobs bench``: the benchmark, one module per section (``run`` imports them all)."""
