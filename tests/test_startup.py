"""The compiled engine's first compilation as a user meets it (docs/benchmarks.md,
"Compile and start-up"): the dashboard's status line and the terminal say it compiles,
with the time so far and the time expected, while the run goes on on NumPy; a sweep's
time per run leaves it out. The compilation itself is stood in for by a warm cache
(the child process then only loads the kernels) and a clock the test moves."""

import types

import pytest
from helpers import rollobs, short, wait_for

from rollobs_app import scenario as sc
from rollobs_app import sweep
from rollobs_app.cli.dashboard import say_compiling
from rollobs_app.core import compiled
from rollobs_app.dashboard import live as lv
from rollobs_app.dashboard import readouts


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def paper(compiled_engine):
    return sc.load(sc.resolve("paper_mu_split")).edits({"numerics.dt": 1e-3, "numerics.segments_per_step": 32})


@pytest.mark.unit
def test_a_warming_note_says_the_time_so_far_and_expected_until_it_ends():
    w = lv.Warming(batch=False, started=3.0)
    assert w.note(5.0) == ""  # not known yet whether it compiles
    w.compiling = True
    assert w.note(15.0).endswith(f"12 s of about {compiled.COMPILE_SECONDS[False]:.0f} s")
    w.ended = 20.0
    assert w.note(25.0) == ""
    loads = lv.Warming(batch=True, started=0.0, compiling=False)  # a load from the cache: nothing to say
    assert loads.note(1.0) == ""


@pytest.mark.integration
def test_the_page_and_the_terminal_say_the_engine_compiles_then_it_takes_over(paper, monkeypatch):
    """The first start ever, as the live run sees it: the kernels not loaded and not in
    the cache, a child process making them. Paused, the status line still counts the
    seconds; the terminal says it at the start, every COMPILE_NOTE_EVERY s and at the
    end; then the run moves onto the compiled engine and the note goes."""
    import subprocess

    gate = __import__("threading").Event()

    def gated_run(*args, **kwargs):
        gate.wait(120)
        return subprocess.run(*args, **kwargs)

    monkeypatch.setattr(compiled, "is_compiled", lambda batch=False: False)
    monkeypatch.setattr(compiled, "in_cache", lambda batch=False: False)
    monkeypatch.setattr(lv, "subprocess", types.SimpleNamespace(run=gated_run))
    clock, lines, said = Clock(), [], {}
    with lv.LiveRun(paper, running=False, clock=clock) as live:
        assert wait_for(lambda: live.warming[False].compiling is True)
        assert live.latest.engine == "numpy"
        say_compiling(live, said, say=lines.append)
        assert lines == [
            f"compiling the compiled engine (first start only, about {compiled.COMPILE_SECONDS[False]:.0f} s); "
            "the page runs on the NumPy engine meanwhile"
        ]
        clock.now = 12.0
        assert wait_for(lambda: "12 s of about" in live.latest.engine_note)  # republished while paused
        status = readouts.status(live.latest)
        assert "compiling the compiled engine" in status and "first start only" in status
        say_compiling(live, said, say=lines.append)
        assert lines[-1].startswith("compiling the compiled engine: 12 s of about")
        # meanwhile the NumPy run leaves the cores to the compile: after stepping it waits
        # (1 − COMPILING_DUTY) / COMPILING_DUTY times as long, and publishes the fewest frames
        waits = []
        live._stop.wait = waits.append  # an instance attribute over Event.wait, for one step
        n = live.request(lambda r: (r._advance(20, deadline=float("inf")), r.sim.n)[1])
        del live._stop.wait
        assert n >= 20 and len(waits) == 1 and waits[0] > 0
        live.request(lambda r: r._adapt(clock.now + 5.0))
        assert live.slowdown == lv.MAX_SLOWDOWN
        clock.now = 15.0
        say_compiling(live, said, say=lines.append)
        assert len(lines) == 2  # not before COMPILE_NOTE_EVERY s since the last line
        clock.now = 30.0
        gate.set()  # the child runs: with the cache warm, it only loads the kernels
        assert wait_for(lambda: live.latest.engine == "numba", timeout=120.0)
        assert live.latest.engine_note == ""
        assert "compiled engine" in readouts.status(live.latest)
        say_compiling(live, said, say=lines.append)
        assert lines[-1] == "the compiled engine is ready after 30 s; the run goes on with it"
        say_compiling(live, said, say=lines.append)
        assert len(lines) == 3  # said once


@pytest.mark.unit
def test_a_sweep_makes_the_engine_ready_first_and_says_the_compile_apart(tmp_path, monkeypatch, compiled_engine):
    """``sweep.prepare`` readies the compiled engine before the sweep is timed: 0 s when the
    kernel is loaded already; when it was not in the cache, the seconds it took, which the
    command prints apart from the time per run."""
    base = sc.load(sc.resolve("paper_mu_split"))
    varies = [sweep.parse_vary("observer.Gamma=2000:4000:lin:2")]
    assert sweep.prepare(base, varies) == 0.0  # loaded in this process already
    monkeypatch.setattr(compiled, "is_compiled", lambda batch=False: False)
    assert sweep.prepare(base, varies) == 0.0  # in the cache: loaded, not compiled
    monkeypatch.setattr(compiled, "in_cache", lambda batch=False: False)
    assert sweep.prepare(base, varies) > 0.0  # "compiled" (a load stands in for it here)
    numpy = base.edits({"numerics.engine": "numpy"})
    assert sweep.prepare(numpy, varies) == 0.0  # nothing to compile on NumPy
    f = tmp_path / "s.toml"
    f.write_text(short(0.05).dumps())
    r = rollobs("sweep", f, "--vary", "observer.Gamma=2000:4000:lin:2", "--export", tmp_path / "s.csv", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "s per run" in r.stdout
    assert "compiling the compiled engine before, first run only" in r.stdout


@pytest.mark.unit
@pytest.mark.parametrize("batch", [False, True])
def test_the_split_compile_compiles_the_signatures_the_step_loops_use(compiled_engine, batch):
    """The first compilation runs on two cores (``Compiled._compile_in_two``): the big
    callees in a child process and here, then the step loop, which loads them from the
    cache. That pays only if each is compiled for the argument types the loops call it
    with: these are among the signatures the loaded step loops hold, for a single run
    and a batch, and no callee has another."""
    from rollobs_app.core.simulation import Simulation

    paper = sc.load(sc.resolve("paper_mu_split"))
    problem = sc.problem_batch([paper, paper]) if batch else paper.problem()
    sim = Simulation(problem, engine="numba")
    c, k = sim._compiled, compiled.kernels()
    for name, sig in c._signatures(sim).items():
        d = getattr(k, name)
        if not d.signatures:  # the step loop came from the cache, without its callees: load this one
            d.compile(sig)
            assert sig in d.stats.cache_hits, name  # in the cache, under these types
        assert d.signatures == [sig], name  # the one the step loop compiled or linked
