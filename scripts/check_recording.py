"""Reads an eusbsp recording with Rerun's own Python SDK and checks that it
holds what `eusbsp inspect --json` reports: the application id, the rows per
entity and the final value of every metric.

usage: python check_recording.py RUN.rrd INSPECT.json
"""

import json
import math
import sys

from rerun.experimental import RrdReader


def main(rrd: str, inspect_json: str) -> int:
    with open(inspect_json, encoding="utf-8") as f:
        ours = json.load(f)
    reader = RrdReader(rrd)
    recordings = reader.recordings()
    apps = sorted({r.application_id for r in recordings})
    problems = []
    if apps != ours["application_ids"]:
        problems.append(f"application ids: rerun {apps}, eusbsp {ours['application_ids']}")
    rows = {}
    static_rows = {}
    last = {}
    for chunk in reader.stream(store=recordings[0]):
        path = chunk.entity_path.lstrip("/")
        if chunk.is_static:
            static_rows[path] = static_rows.get(path, 0) + chunk.num_rows
            continue
        rows[path] = rows.get(path, 0) + chunk.num_rows
        parts = path.split("/")
        if len(parts) == 3 and parts[0] == "metrics":
            batch = chunk.to_record_batch()
            names = batch.schema.names
            column = next(c for c in names if c.endswith("Scalars:scalars"))
            steps = batch.column(names.index("step")).to_pylist()
            values = batch.column(names.index(column)).to_pylist()
            for step, value in zip(steps, values):
                key = (parts[1], parts[2])
                if value and (key not in last or step >= last[key][0]):
                    last[key] = (step, value[0])
    for path, entity in ours["entities"].items():
        if entity["rows"] != rows.get(path, 0) or entity["static_rows"] != static_rows.get(path, 0):
            problems.append(
                f"{path}: rerun {rows.get(path, 0)} rows + {static_rows.get(path, 0)} static, "
                f"eusbsp {entity['rows']} + {entity['static_rows']}"
            )
    missing = set(rows) | set(static_rows)
    missing -= set(ours["entities"])
    if missing:
        problems.append(f"entities eusbsp does not report: {sorted(missing)}")
    for (method, metric), (_, value) in sorted(last.items()):
        theirs = ours["final_metrics"].get(method, {}).get(metric)
        if theirs is None or not math.isclose(value, theirs, rel_tol=1e-12, abs_tol=1e-15):
            problems.append(f"metrics/{method}/{metric}: rerun {value}, eusbsp {theirs}")
    for p in problems:
        print(f"error: {rrd}: {p}", file=sys.stderr)
    if not problems:
        print(
            f"{rrd}: Rerun's reader agrees with eusbsp inspect: {len(rows) + len(static_rows)} "
            f"entities, {len(last)} final metrics"
        )
    return 1 if problems else 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1], sys.argv[2]))
