"""rollobs: adaptive boundary observers of rolling-contact ODE-PDE systems.

One folder per layer (docs/architecture.md): ``core`` (the numerics: ``System``, the
paper's class; ``Problem``, one run of it; ``Simulation``; the one stepping loop in
``core.driver``; ``Trajectory``), ``vehicle`` (the paper's Section 4 example and the
column schema of its outputs), ``scenario`` (TOML files → Problems), ``io`` (CSV,
figures, Rerun recordings), ``sweep``, ``dashboard``, ``bench`` and ``cli``.
"""

__version__ = "0.1.0"
