"""``fastslam-bench data list|fetch NAME|path NAME``: the catalogue of external datasets."""

from __future__ import annotations

import json

from . import add_verb

EXAMPLES = """examples:
  fastslam-bench data list
  fastslam-bench data fetch mrclam-6 --progress
  fastslam-bench data path bailey-webmap

environment:
  FASTSLAM_BENCH_DATA_DIR   the cache directory fetch writes into (default: the user's cache, see data list)
  FASTSLAM_BENCH_DATA_PATH  directories (':'-separated) holding local copies, e.g. courses/bailey_webmap.json,
                            mrclam/MRCLAM_Dataset6 (the development tree's ../shared/data is always searched)
  FASTSLAM_BENCH_DATA_URL   a mirror: fetch downloads MIRROR/<file name> instead of the dataset's source
  FASTSLAM_BENCH_REQUIRE_DATA=1  tests that need a missing dataset fail instead of skipping
"""


def register(sub):
    p = add_verb(sub, "data",
                 "list, fetch and locate the external datasets (Bailey's maps, MRCLAM, Victoria Park)",
                 EXAMPLES,
                 description="The catalogue of external datasets (datasets/catalog.py): what each is, its "
                             "source and citation, whether it is present on this machine and where. "
                             "fetch downloads into the user's cache directory and checks sha256 hashes.")
    s = p.add_subparsers(dest="action", metavar="ACTION")
    s.required = True
    ls = s.add_parser("list", help="every known dataset and whether it is present")
    ls.add_argument("--json", action="store_true", help="print the list as JSON")
    f = s.add_parser("fetch", help="download, check and unpack a dataset into the cache")
    f.add_argument("name", help="dataset name (see data list)")
    f.add_argument("--progress", action="store_true", help="show a progress bar")
    pa = s.add_parser("path", help="print where a dataset is (exit 2 if absent)")
    pa.add_argument("name", help="dataset name (see data list)")
    p.set_defaults(func=run)


def run(args) -> int:
    from datasets import catalog

    if args.action == "list":
        rows = [catalog.describe(name) for name in catalog.CATALOG]
        if args.json:
            print(json.dumps({"cache": str(catalog.cache_dir()), "datasets": rows}, indent=2))
            return 0
        print(f"cache directory: {catalog.cache_dir()}")
        for r in rows:
            print(f"{r['name']:15s} {r['status']:8s} {r['title']}")
            print(f"{'':15s} source {r['source']}; size {r['size']}")
            print(f"{'':15s} {r['citation']}")
            if r["path"]:
                print(f"{'':15s} at {r['path']}")
            if r["notes"]:
                print(f"{'':15s} note: {r['notes']}")
        return 0
    if args.action == "fetch":
        print(catalog.fetch(args.name, progress=args.progress))
        return 0
    print(catalog.require(args.name))
    return 0
