"""The live dashboard (viser): the only package that imports viser.

``Dashboard`` (app.py) serves the page: its controls, their callbacks and the UI loop;
``Layout`` (layout.py) the served model's columns; ``Plots`` (plots.py) the six live
charts, built from them; ``readouts`` (readouts.py) the status and readout text;
``compare`` (compare.py) the comparison table; ``numerics`` (numerics.py) the time step
on a scheme switch; the model's ``Scene`` (``models/<name>/scene.py``, handed viser's
scene) the 3D view; ``LiveRun`` (live.py) owns the simulation
thread; ``Playback`` (playback.py) replays a recording; ``guard`` (guard.py) is the one
place that touches viser's internals. What drives the page in headless Chromium (for
the tests, the bench and the screenshots) is tooling, in ``bench/browser.py``.
"""
