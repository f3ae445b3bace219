"""``rollobs bench`` section 5 (``cluster``): ``rollobs sweep`` on this machine's
cores through Dask (``--dask local``) against the same sweep in one process, and what
a task costs Dask beyond its computation (the per-task overhead)."""

from __future__ import annotations

import time

from .accuracy import paper_base
from .registry import Context, Table, section

WORKERS = 2


def grid(quick: bool) -> list[str]:
    n = 4 if quick else 32  # n × n variations: 1024 in the bench
    return [f"observer.Gamma=2000:20000:log:{n}", f"observer.rho=10:40:lin:{n}"]


@section("cluster", order=50)
def cluster(ctx: Context) -> Table:
    from ..sweep import parse_vary, sweep, sweep_columns

    title = f"5. Sweeps on a Dask cluster (--dask local, {WORKERS} workers, against one process)"
    try:
        import distributed  # noqa: F401

        from ..sweep.cluster import DaskExecutor
    except ImportError:
        return Table(
            key="cluster",
            title=title,
            columns=["what"],
            rows=[],
            notes=["not measured: dask.distributed is not installed (pip install 'rollobs[dask]')"],
        )
    base = paper_base(ctx).edit("run.duration", 0.2 if ctx.quick else 2.0)
    varies = [parse_vary(v) for v in grid(ctx.quick)]
    n = len(varies[0].values) * len(varies[1].values)
    batch_size = max(1, n // 8)  # 8 tasks: each worker gets several
    tiny = base.edit("run.duration", base.numerics.dt)  # one step: a task that is nearly all overhead
    tiny_varies = [parse_vary("observer.rho=10:40:lin:32")]
    ctx.log("sweeps on a Dask cluster")
    local_rows, local = ctx.timed(lambda: sweep(base, varies, batch_size=batch_size), label=f"{n} runs, one process")
    _, tiny_local = ctx.timed(lambda: sweep(tiny, tiny_varies, batch_size=1), label="32 one-step tasks, one process")
    t0 = time.perf_counter()
    with DaskExecutor("local", n_workers=WORKERS) as ex:
        startup = time.perf_counter() - t0
        dask_rows, dask = ctx.timed(
            lambda: sweep(base, varies, batch_size=batch_size, executor=ex), label=f"{n} runs, Dask"
        )
        _, tiny_dask = ctx.timed(
            lambda: sweep(tiny, tiny_varies, batch_size=1, executor=ex), label="32 one-step tasks, Dask"
        )
    cols = sweep_columns(local_rows, [v.key for v in varies])
    same = [[repr(r[c]) for c in cols] for r in local_rows] == [[repr(r[c]) for c in cols] for r in dask_rows]
    # one-step tasks: their computation is the local wall time; what Dask adds, per task
    overhead = (tiny_dask.median - tiny_local.median / WORKERS) / 32
    rows = [
        {
            "run": f"{n} variations, batches of {batch_size}, one process",
            "wall [s]": local.median,
            "n": local.n,
            "spread [s]": local.spread(),
            "speed-up": 1.0,
            "same rows": "—",
            "timing": local.to_json(),
        },
        {
            "run": f"the same on --dask local ({WORKERS} workers)",
            "wall [s]": dask.median,
            "n": dask.n,
            "spread [s]": dask.spread(),
            "speed-up": local.median / dask.median,
            "same rows": "yes" if same else "NO",
            "timing": dask.to_json(),
        },
    ]
    return Table(
        key="cluster",
        title=title,
        columns=["run", "wall [s]", "n", "spread [s]", "speed-up", "same rows"],
        rows=rows,
        notes=[
            f"The paper run ({base.run.duration:g} s, default scheme), Γ × ϱ grid; one task per batch. "
            f"Starting the LocalCluster took {startup:.2f} s (not in the times above).",
            f"Per-task overhead: {1e3 * overhead:.0f} ms (32 one-step tasks: {tiny_dask.median:.2f} s on "
            f"Dask, {tiny_local.median:.2f} s of computation in one process). A cluster pays off once "
            "a task's computation is well above that, and there are more tasks than workers.",
        ],
    )
