"""`fri run PROTOCOL --out DIR [--workers N] [--dask ADDR] --json` — a protocol headless.

Writes the same files as ``export.zip`` into DIR and keeps its SQLite store in DIR/.fri (so
running the same command again after a kill resumes: only the missing trials run). Progress on
stderr (trials, then the analysis); then each expected finding with its statistic and verdict and
the output folder, or with --json the summary on stdout: per condition success rate and mean
activation per area, per contrast the t per area, and each finding.
"""
from __future__ import annotations

from pathlib import Path

from fri_app.cli.main import command


def register(sub) -> None:
    p = command(sub, "run", help="run a protocol headless and write its results",
                description="A whole protocol headless: its trials on the worker pool, then the simulated "
                            "study (BOLD, GLM, findings), written into --out as export.zip holds it. The "
                            "run's database (fri.sqlite3, fri.lock) is kept apart in --out/.fri: running "
                            "the same command again after an interruption runs only the missing trials.",
                examples=["fri run precision-vs-power --out pvp --json",
                          "fri run my-protocol.json --out mine --workers 2 --trials-per-condition 4",
                          "fri run quick --out aip-out --lesion tms-aip --name 'AIP out'"])
    p.add_argument("protocol", help="a shipped protocol name or a protocol .json file")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--workers", type=int, default=None, help="worker processes for trials (default 2)")
    p.add_argument("--dask", default=None, metavar="ADDR", help="Dask scheduler address (tcp://…)")
    p.add_argument("--seed", type=int, default=None, help="overrides the protocol's seed")
    p.add_argument("--trials-per-condition", type=int, default=None,
                   help="overrides the protocol's trials per condition")
    p.add_argument("--lesion", default=None, help="a shipped lesion for every condition (see `fri lesions`)")
    p.add_argument("--connectome", default=None, help="a shipped connectome for every condition")
    p.add_argument("--name", default=None, help="a name for the run, in report.md")
    p.add_argument("--note", default=None, help="a note kept with the run, in report.md")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=_run)


def _run(args) -> int:
    import sys
    import threading

    from fri_app.service.runs.executors import make_executor, start_fork_server

    if args.dask is None:  # the workers' server imports the trial's modules while this reads on
        start_fork_server()
    from fri_app.cli.main import emit_json
    from fri_app.service import protocol as protocol_mod
    from fri_app.service.settings import load_settings

    settings = load_settings(workers=args.workers, dask=args.dask)
    trial_fn = getattr(args, "trial_fn", None)
    # The workers start first, from a thread: the fork server imports MuJoCo and the brain before
    # it forks them (~0.4 s), and meanwhile this thread validates the protocol and starts the
    # analysis's warm-up, whose imports run beside the workers' start and then their trials.
    executor = make_executor(settings.workers, settings.dask)
    starting = threading.Thread(target=_start_workers, args=(executor, trial_fn),
                                name="fri-start-workers", daemon=True)
    starting.start()
    warmup = None
    try:
        proto = protocol_mod.load(args.protocol)  # validated
        from fri_app.service.runs.headless import AnalysisWarmup, run_protocol

        warmup = AnalysisWarmup(proto).start()
        for line in protocol_mod.design_warnings(proto, args.trials_per_condition):
            print(f"fri run: warning: {line}", file=sys.stderr)
        summary = run_protocol(args.protocol, args.out, settings, seed=args.seed,
                               trials_per_condition=args.trials_per_condition, progress=True,
                               trial_fn=trial_fn, name=args.name, note=args.note,
                               lesion=args.lesion, connectome=args.connectome, executor=executor,
                               warmup=warmup)
    except BaseException:  # a bad protocol, the store locked by another fri: no worker is left
        starting.join()
        executor.shutdown(kill=True)
        if warmup is not None:
            warmup.finish(wait=False)
        raise
    if args.json:
        emit_json(summary)
        return 0
    from fri_app.service.findings import counts_line, format_statistic, registry_cells

    for f in summary["findings"]:
        mark = "reproduced" if f["reproduced"] else "not reproduced"
        stat = format_statistic(f)
        dof = summary.get("dof", {}).get(f.get("contrast"))
        if dof is not None and stat.startswith("t = "):
            stat = f"t({dof}) = " + stat[len("t = "):]
        verified, kind, counted = registry_cells(f)
        print(f"{mark}: {f['finding']} ({f['source']}; {verified}, {kind}, counted: {counted})\n    {stat}")
    print(f"{summary['reproduced']} of {summary['expected']} findings reproduced; {counts_line(summary.get('counts'))}")
    print(f"results in {Path(summary['out_dir']).resolve()}")
    return 0


def _start_workers(executor, trial_fn) -> None:
    """``executor.warm`` in a thread. What fails here fails again when the run hands the pool its
    first trial, and is reported there (as the run's error), not as this thread's traceback."""
    warm = getattr(executor, "warm", None)
    if warm is None:
        return
    try:
        warm(trial_fn)
    except Exception:  # noqa: BLE001, S110 — reported by the run's first submission
        pass
