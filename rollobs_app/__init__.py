"""rollobs: adaptive boundary observers of rolling-contact ODE-PDE systems.

One folder per layer (docs/architecture.md): ``core`` (the numerics: ``System``, the
paper's class; ``Problem``, one run of it; ``Simulation``; the one stepping loop in
``core.driver``; ``Trajectory``), ``models`` (the models of the class: the paper's
Section 4 vehicle, a scalar one; each with the column schema of its outputs),
``scenario`` (TOML files → Problems), ``io`` (CSV,
figures, Rerun recordings), ``sweep``, ``dashboard``, ``bench`` and ``cli``.
"""

__version__ = "0.1.0"
