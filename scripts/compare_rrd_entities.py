"""Compare the entity trees of two rerun recordings (rerun's own reader).

    .venv/bin/python scripts/compare_rrd_entities.py BEFORE.rrd AFTER.rrd

Prints each file's entity paths with the components logged on them and exits 1 when the
two differ (a refactor must not change what a recording holds, only how it is written).
"""

from __future__ import annotations

import sys

from rerun.chunk import RrdReader


def entity_tree(path: str) -> dict[str, set[str]]:
    """entity path -> component names logged on it (recording store only, not the blueprint)."""
    out: dict[str, set[str]] = {}
    for ch in RrdReader(path).stream():
        names = {n for n in ch.to_record_batch().schema.names if ":" in n or n.startswith("kgn_")}
        out.setdefault(ch.entity_path, set()).update(names)
    return out


def main(before: str, after: str) -> int:
    a, b = entity_tree(before), entity_tree(after)
    for ent in sorted(set(a) | set(b)):
        mark = " " if a.get(ent) == b.get(ent) else "!"
        print(f"{mark} {ent}: {', '.join(sorted(b.get(ent, a.get(ent, set()))))}")
        if mark == "!":
            print(f"    before: {sorted(a.get(ent, []))}\n    after:  {sorted(b.get(ent, []))}")
    same = a == b
    print(f"{len(a)} entities before, {len(b)} after: {'same tree' if same else 'DIFFERENT'}")
    return 0 if same else 1


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1], sys.argv[2]))
