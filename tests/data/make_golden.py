"""Writes golden_1s.rrd and golden_1s.csv (its series, as `rollobs replay --export`
writes them). Run once, from the repository root: python tests/data/make_golden.py"""

from pathlib import Path

from rollobs_app.core.metrics import summary
from rollobs_app.core.problem import Event
from rollobs_app.io.export import export
from rollobs_app.io.rrd import RrdWriter, read
from rollobs_app.scenario import load, simulate_scenario

HERE = Path(__file__).resolve().parent
EVENT = Event(t=0.5, step=500, key="friction.theta_1", value=0.9)

if __name__ == "__main__":
    scenario = load(HERE / "golden_1s.toml")
    with RrdWriter(HERE / "golden_1s.rrd", scenario, recording_id="golden-1s-schema-1") as writer:
        writer.event(EVENT)
        traj = simulate_scenario(scenario, events=[EVENT], sinks=[writer])
        writer.close(summary(traj))
    export(read(HERE / "golden_1s.rrd"), HERE / "golden_1s.csv")
