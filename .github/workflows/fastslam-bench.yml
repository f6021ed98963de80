# fastslam-bench CI for your own repository.
# - on push / pull request: the README's test command, then .ci/after-tests (the `ci` sweep and its
#   regression gate against validation/reference/ci.json; the job fails on a meaningful regression),
#   then the README's main command (the demo sweep and its report, uploaded as an artifact);
# - nightly (schedule, or by hand): the slow tests, the `nightly` sweep, its report uploaded as an
#   artifact, the gate against validation/reference/nightly.json and the last five nightlies, the history
#   database (kept in the actions cache between nights) and its trend report.
name: fastslam-bench

on:
  push:
  pull_request:
  schedule:
    - cron: "17 2 * * *"
  workflow_dispatch:

jobs:
  test:
    if: github.event_name == 'push' || github.event_name == 'pull_request'
    runs-on: ubuntu-latest
    timeout-minutes: 60
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Tests (the README's test command)
        run: python3 -m venv .venv && .venv/bin/pip install -q -e '.[test]' && .venv/bin/python -m pytest -m "not slow" -q
      - name: ci sweep and regression gate
        run: .ci/after-tests
      - name: Main job (the README's main command, the demo)
        run: python3 -m venv .venv && .venv/bin/pip install -q -e . && .venv/bin/fastslam-bench demo
      - name: upload the demo report
        uses: actions/upload-artifact@v4
        with:
          name: demo-report
          path: out/demo/report

  nightly:
    if: github.event_name == 'schedule' || github.event_name == 'workflow_dispatch'
    runs-on: ubuntu-latest
    timeout-minutes: 180
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install
        run: python3 -m venv .venv && .venv/bin/pip install -q -e '.[test]'
      - name: Slow tests
        run: .venv/bin/python -m pytest -m slow -q
      - name: restore the nightly history
        uses: actions/cache/restore@v4
        with:
          path: history.duckdb
          key: fastslam-bench-history-${{ github.ref_name }}-${{ github.run_id }}
          restore-keys: fastslam-bench-history-${{ github.ref_name }}-
      - name: nightly sweep
        run: .venv/bin/fastslam-bench sweep --profile nightly -o out/nightly --no-progress --allow-failures
      - name: real-data sweeps (slow lane; docs/realdata.md)
        run: |
          .venv/bin/fastslam-bench sweep --profile realdata-victoria -o out/realdata-victoria --no-progress --allow-failures
          for d in 1 2 3 4 5 6 7 8 9; do
            if .venv/bin/fastslam-bench data fetch mrclam-$d; then
              .venv/bin/fastslam-bench sweep --profile realdata-mrclam --data mrclam-$d -o out/realdata-mrclam-$d --no-progress --allow-failures
            else echo "MRCLAM Dataset $d not available: not run"; fi
          done
      - name: regression gate (reference, and the last 5 nightlies once there are any)
        id: gate
        run: |
          if [ -f history.duckdb ]; then db="--db history.duckdb --window 5"; else db=""; fi
          .venv/bin/fastslam-bench gate out/nightly --reference validation/reference/nightly.json $db
      - name: history and trends
        if: always()
        run: |
          .venv/bin/fastslam-bench history add out/nightly --db history.duckdb
          .venv/bin/fastslam-bench history report --db history.duckdb -o out/trends
      - name: save the nightly history
        if: always()
        uses: actions/cache/save@v4
        with:
          path: history.duckdb
          key: fastslam-bench-history-${{ github.ref_name }}-${{ github.run_id }}
      - name: report
        if: always()
        run: .venv/bin/fastslam-bench report out/nightly -o out/nightly/report
      - name: upload the report
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: nightly-report
          path: out/nightly/report
      - name: upload the trends and the history
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: nightly-trends
          path: |
            out/trends
            history.duckdb
