"""``fastslam-bench gate DIR --reference FILE | --db FILE [--window K] [--update]``: the regression gate."""

from __future__ import annotations

from . import _limits, add_verb

EXAMPLES = """examples:
  fastslam-bench gate out/ci --reference validation/reference/ci.json
  fastslam-bench gate out/nightly --db history.duckdb --window 5          # against the last 5 nightlies
  fastslam-bench gate out/nightly --reference validation/reference/nightly.json --db history.duckdb
  fastslam-bench gate out/ci --reference validation/reference/ci.json --update   # accept this sweep
exit status: 0 pass, 1 a regression (accuracy, divergence, consistency or normalised wall/CPU time), too little
compared, or a gated metric missing from the reference (unless --allow-new), 2 bad input
"""

DESCRIPTION = """Compare a sweep with a reference file and/or the pooled last K sweeps of the same profile in
a history database: ATE, map RMSE and NEES shares trial by trial where both hold the same logs (paired
signed-rank tests, Holm; docs/gate.md), else median errors with bootstrap intervals; divergence rates
(Fisher), and the estimators' wall and CPU times each divided by the sweep's calibration workload's time on
the same clock. Prints failed runs and warnings (a different profile or config hash) first; appends its
Markdown to $GITHUB_STEP_SUMMARY when set."""


def register(sub):
    p = add_verb(sub, "gate", "compare a sweep with a reference of metric distributions (exit 1 on a "
                 "statistically meaningful regression)", EXAMPLES,
                 description=DESCRIPTION)
    p.add_argument("sweep_dir", metavar="DIR", help="sweep directory (runs.parquet)")
    p.add_argument("--reference", metavar="FILE", help="reference JSON (e.g. validation/reference/ci.json)")
    p.add_argument("--db", metavar="FILE", help="history database (fastslam-bench history add)")
    p.add_argument("--window", type=int, default=5, metavar="K",
                   help="with --db: pool the last K sweeps of this sweep's profile (default %(default)s)")
    p.add_argument("--update", action="store_true", help="rewrite the reference from this sweep")
    p.add_argument("--allow-new", action="store_true",
                   help="pass although the reference lacks a gated metric this sweep has (listed, not gated); "
                        "by default that fails the gate")
    _limits.add_force(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from datasets.files import check_output

    if args.update and args.reference:  # before any work: the reference is an output here
        check_output(args.reference, force=args.force, field="--reference")

    return run_gate(args.sweep_dir, args.reference, update=args.update, db=args.db, window=args.window,
                    allow_new=args.allow_new)


def _calibration(root) -> dict | None:
    """The sweep's calibration seconds per clock ({"wall": s, "cpu": s}), None when it has none."""
    from validation.rundir.calibration import calibration_clocks

    c = calibration_clocks(root)
    return c if any(c.values()) else None


def _failed_runs(data) -> tuple[int, int]:
    runs = data.runs
    return (int((runs["status"] != "ok").sum()) if "status" in runs and len(runs) else 0), int(len(runs))


def reference_from_history(db, profile: str, window: int, exclude: str | None = None) -> dict:
    """The gate reference pooling the last ``window`` sweeps of ``profile`` in the history ``db``."""
    from validation.history import last_sweeps
    from validation.history_input import check_comparable
    from validation.judge.gate import reference_from_pool

    last, entries = last_sweeps(db, profile, window, exclude)
    ref = reference_from_pool(last, entries, profile, f"history {db}: last {len(last)} sweep(s) of profile {profile!r}")
    check_comparable(ref, db)
    return ref


def run_gate(sweep_dir, reference_path=None, update: bool = False, stream=None, db=None, window: int = 5,
             allow_new: bool = False) -> int:
    """Compare with a reference file and/or the history (or with ``update``, rewrite the reference);
    returns the exit status (0 pass, 1 fail). Writes gate.md and gate.json into the sweep directory and
    appends the Markdown to ``$GITHUB_STEP_SUMMARY`` when set."""
    import json
    import os
    import sys
    from pathlib import Path

    from datasets.errors import ConfigError
    from datasets.files import write_output_text
    from validation.judge.gate import (
        DEFAULT_SETTINGS,
        calibration_note,
        compare,
        distributions,
        load_reference,
        make_reference,
        markdown,
        preamble,
        reference_clocks,
        summary_line,
    )
    from validation.rundir.results import load_sweep_dir

    stream = stream or sys.stdout
    data = load_sweep_dir(sweep_dir, series=False)
    root = Path(sweep_dir)
    n_failed, n_runs = _failed_runs(data)
    if n_failed:  # first: a sweep with failed tasks is not what it claims to be
        print(f"gate: {n_failed} of {n_runs} runs of this sweep FAILED (counted as diverged; see runs.parquet, "
              f"column error)", file=stream)
    cal = _calibration(data.root)
    if update:
        if reference_path is None:
            raise ConfigError("--update needs --reference FILE", field="--update")
        old = None
        if Path(reference_path).exists():
            try:
                old = load_reference(reference_path)
            except ConfigError:
                old = None
        doc = make_reference(data, (old or {}).get("settings"), cal)
        n_ok = int((data.runs["status"] == "ok").sum()) if len(data.runs) and "status" in data.runs else 0
        if not doc["entries"] or n_ok == 0:
            what = "no" if not len(data.runs) else "only failed"
            raise ConfigError(f"refusing to write a reference from a sweep with {what} results (a gate against it "
                              "would compare nothing)", path=root, field="--update")
        if old is not None:  # what moved, in the old reference's units (its calibration clocks)
            res = compare(old, distributions(data.runs, doc["settings"], cal, reference_clocks(old)))
            print(markdown(res, res.moved(), "Changes adopted into the reference"), file=stream)
        # through the output guard (no link, FIFO or device; recorded); whether an existing file may be
        # replaced was decided before the work (in run: the record, or --force)
        write_output_text(reference_path, json.dumps(doc, indent=1) + "\n", field="--reference", force=True)
        print(f"gate: reference {reference_path} written from {root} ({len(doc['entries'])} entries)", file=stream)
        return 0
    refs = []
    if reference_path is not None:
        refs.append((str(reference_path), load_reference(reference_path)))
    if db is not None:
        from validation.history import sweep_id

        ref = reference_from_history(db, data.name, window, exclude=sweep_id(data.manifest, data.runs))
        refs.append((ref["source"], ref))
    if not refs:
        raise ConfigError("give --reference FILE and/or --db FILE", field="--reference")
    results, sections, lines = [], [], []
    for what, ref in refs:
        for w in preamble(data, ref, f"the reference ({what})"):
            print(w, file=stream)
            lines.append(w)
        cur = distributions(data.runs, ref.get("settings"), cal, reference_clocks(ref))
        res = compare(ref, cur, allow_new=allow_new)
        note = calibration_note(ref, cal, {**DEFAULT_SETTINGS, **(ref.get("settings") or {})})
        if note:
            res.notes.insert(0, note)
        results.append((what, res))
    for what, res in results:
        moved = res.moved()
        line = summary_line(res) + (f" against {what}" if len(results) > 1 else "")
        text = markdown(res, moved, "What moved") if moved else "_nothing moved_\n" + "".join(
            f"- note: {n}\n" for n in res.notes)
        print(text, file=stream)
        print(line, file=stream)
        lines.append(line)
        sections.append((what, res, line))
    passed = all(res.passed for _, res in results)
    head = (f"**{n_failed} of {n_runs} runs failed** (counted as diverged)\n\n" if n_failed else "")
    warnings = "".join(f"- {w}\n" for w in lines if w.startswith("warning"))
    full = f"# Regression gate: {data.name}\n\n{head}" + warnings + "\n"
    for what, res, line in sections:
        full += f"## Against {what}\n\n{line}\n\n" + markdown(res, res.moved(), "What moved") + "\n" \
            + markdown(res, res.rows, "Every entry") + "\n"
    def in_sweep(p):  # the gate's own files in a sweep directory (its manifest is the record)
        return p.name in ("gate.md", "gate.json") and (p.parent / "manifest.json").is_file()

    write_output_text(root / "gate.md", full, field="DIR", ours=in_sweep)
    write_output_text(root / "gate.json", json.dumps({
        "passed": passed, "summary": " | ".join(line for _, _, line in sections), "n_failed_runs": n_failed,
        "warnings": [w for w in lines if w.startswith("warning")],
        "comparisons": [{"reference": what, "passed": res.passed, "summary": line,
                         "rows": [r.__dict__ for r in res.rows], "notes": res.notes}
                        for what, res, line in sections],
        "reference": sections[0][0], "rows": [r.__dict__ for r in sections[0][1].rows],
        "notes": sections[0][1].notes}, indent=1) + "\n", field="DIR", ours=in_sweep)
    summary_file = os.environ.get("GITHUB_STEP_SUMMARY")
    if summary_file:
        step = f"# Regression gate: {data.name}\n\n{head}" + warnings + "\n"
        for what, res, line in sections:
            step += f"{line}\n\n" + markdown(res, res.moved(), f"What moved against {what}") + "\n"
        with open(summary_file, "a") as f:
            f.write(step)
    return 0 if passed else 1
