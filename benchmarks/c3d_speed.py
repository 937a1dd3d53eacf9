"""C3D read and write speed in MB/s on the real cmu41 and gait_pig files.

python benchmarks/c3d_speed.py [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, best_seconds, machine

from mocap_core.io.c3d import read_take, write_filled_c3d


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", default="")
    args = parser.parse_args()
    files = sorted((DATA / "cmu41").glob("*.c3d")) + sorted((DATA / "gait_pig").glob("*.c3d"))
    total_mb = sum(f.stat().st_size for f in files) / 2**20
    takes = {}
    read_s = best_seconds(lambda: takes.update({f: read_take(f) for f in files}), 3)
    with tempfile.TemporaryDirectory() as tmp:
        write_s = best_seconds(lambda: [write_filled_c3d(f, takes[f], Path(tmp) / f.name) for f in files], 3)
    result = {
        "files": len(files),
        "megabytes": total_mb,
        "read_mb_per_s": total_mb / read_s,
        "write_mb_per_s": total_mb / write_s,
        "machine": machine(),
    }
    print(
        f"{len(files)} files, {total_mb:.1f} MB: read {result['read_mb_per_s']:.1f} MB/s "
        f"(parse + validation + checksum), write {result['write_mb_per_s']:.1f} MB/s "
        f"(re-read source + write + rename) ({machine()})"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
