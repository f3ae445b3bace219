"""The numerics: NumPy only, no files, no UI (docs/architecture.md, "Layers").

system (the paper's class) → problem (one run of it) → observer (the right-hand sides
of plant, sensor and observer) and stepping (the schemes' pieces) → simulation (the
state and one step) → outputs (what is derived from the state) → driver (the one
stepping loop every run, batch and live dashboard goes through).
"""
