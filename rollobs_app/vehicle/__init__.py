"""The paper's example (Section 4): the single-track vehicle with distributed Dahl
friction (``model``), and the one column schema of its outputs (``columns``)."""
