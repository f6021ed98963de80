"""The claim map of a sweep directory from its runs table alone, as the report computes it (the
report's seed, `claim_map.cells` and `map_document`, the level that until_decided.json gives), for
sweeps whose per-epoch series is too large to load (the 150-seed claims map: series.parquet 1.2 GB on
disk, tens of GB in memory; the report reads it for its NEES figures and claims 4 and 5).

Usage: python docs/scripts/map_only.py SWEEP_DIR OUT_DIR [SEEDS [LEVEL]]
SEEDS: judge only the first SEEDS seed indices (a look of --until-decided); LEVEL: the interval level
(default: the look level from until_decided.json, else the report's 95 %). Writes OUT_DIR/map.json and
the report's map figures, and prints the map's summary line."""
import json
import sys
from pathlib import Path

from validation.judge import claim_map
from validation.present import figures
from validation.present.report import DEFAULT_SEED, _course_text
from validation.rundir.results import load_sweep_dir, prepare_runs
from validation.stats import report_streams

src, out = sys.argv[1], Path(sys.argv[2])
seeds = int(sys.argv[3]) if len(sys.argv) > 3 else None
out.mkdir(parents=True, exist_ok=True)
data = load_sweep_dir(src, series=False)
runs = prepare_runs(data.runs)
if seeds is not None:
    runs = runs[runs.seed_index < seeds].reset_index(drop=True)
r_claims = report_streams(DEFAULT_SEED)[0]
looks = claim_map.until_decided_levels(data.root)
level = float(sys.argv[4]) if len(sys.argv) > 4 else (looks["look_level"] if looks else claim_map.DEFAULT_LEVEL)
course = _course_text(data.config.get("course", "")) if data.config.get("course") else ""
cells = claim_map.cells(runs, seed=r_claims, default_course=course, level=level)
doc = claim_map.map_document(cells, level, looks)
(out / "map.json").write_text(json.dumps(doc, indent=1) + "\n")
print(claim_map.map_line(doc), f"(level {level:.4g}, {len(runs)} runs)")
figures.claim_map(out, cells)
