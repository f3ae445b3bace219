"""Writes synthetic_log.csv: a SYNTHETIC measurement log, made by rollobs, not measured.
The paper's run for 3 s with white sensor noise (std 0.01 m/s on Y1, 5 m/s² on Y2),
the log's columns only, at 1 kHz. Run from the repository root:
python tests/data/make_sample_log.py (tests/test_estimate.py checks it is what this writes)."""

from pathlib import Path

from rollobs_app.io.export import write_csv
from rollobs_app.scenario import load, resolve, simulate_scenario

HERE = Path(__file__).resolve().parent
COLUMNS = ("t", "delta_1", "delta_2", "Y1_1", "Y1_2", "Y2_1", "Y2_2")
EDITS = {"run.duration": 3.0, "sensors.noise_Y1": [0.01, 0.01], "sensors.noise_Y2": [5.0, 5.0], "run.seed": 7}


def sample_series() -> dict:
    series = simulate_scenario(load(resolve("paper_mu_split")).edits(EDITS)).series()
    return {c: series[c] for c in COLUMNS}


if __name__ == "__main__":
    write_csv(HERE / "synthetic_log.csv", sample_series())
