"""Reads a DexDiff dataset with pyarrow alone and checks it against its meta/info.json:
every declared feature is a column of the declared type and shape, the row counts match the
totals, and the episode table's index ranges tile the frames."""
import json
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq


def fail(msg):
    print(f"FAIL: {msg}")
    sys.exit(1)


def main(root):
    root = Path(root)
    info = json.loads((root / "meta/info.json").read_text())
    if info["codebase_version"] != "v3.0":
        fail(f"codebase_version {info['codebase_version']}")
    data_path = root / info["data_path"].format(chunk_index=0, file_index=0)
    data = pq.read_table(data_path)
    if data.num_rows != info["total_frames"]:
        fail(f"{data.num_rows} frames, info says {info['total_frames']}")
    scalar = {"float32": pa.float32(), "int64": pa.int64(), "bool": pa.bool_()}
    for name, feat in info["features"].items():
        if name not in data.column_names:
            fail(f"feature {name} has no column")
        t = data.schema.field(name).type
        if feat["dtype"] == "image":
            if not pa.types.is_struct(t) or t.get_field_index("bytes") < 0:
                fail(f"{name}: image column of type {t}")
            continue
        if feat["shape"] == [1]:
            if t != scalar[feat["dtype"]]:
                fail(f"{name}: type {t}, expected {feat['dtype']}")
        else:
            if not (pa.types.is_fixed_size_list(t) or pa.types.is_list(t)):
                fail(f"{name}: type {t}, expected a list")
            if t.value_type != scalar[feat["dtype"]]:
                fail(f"{name}: items {t.value_type}, expected {feat['dtype']}")
            if pa.types.is_fixed_size_list(t) and t.list_size != feat["shape"][0]:
                fail(f"{name}: width {t.list_size}, expected {feat['shape'][0]}")
            names = feat.get("names")
            if names is not None and len(names) != feat["shape"][0]:
                fail(f"{name}: {len(names)} names for shape {feat['shape']}")
    index = data.column("index").to_pylist()
    if index != list(range(info["total_frames"])):
        fail("index is not 0..total_frames-1")
    episodes = pq.read_table(root / info["episodes_path"].format(chunk_index=0, file_index=0))
    if episodes.num_rows != info["total_episodes"]:
        fail(f"{episodes.num_rows} episodes, info says {info['total_episodes']}")
    tasks = pq.read_table(root / "meta/tasks.parquet")
    if tasks.num_rows != info["total_tasks"]:
        fail(f"{tasks.num_rows} tasks, info says {info['total_tasks']}")
    ep_index = data.column("episode_index").to_pylist()
    start = 0
    for row in episodes.to_pylist():
        if row["dataset_from_index"] != start or row["dataset_to_index"] - start != row["length"]:
            fail(f"episode {row['episode_index']} does not start where the previous ended")
        if set(ep_index[start:row["dataset_to_index"]]) != {row["episode_index"]}:
            fail(f"frames of episode {row['episode_index']} are mislabelled")
        if row["tasks"] != [row["strategy"]]:
            fail(f"episode {row['episode_index']}: tasks {row['tasks']} vs strategy {row['strategy']}")
        start = row["dataset_to_index"]
    stats = json.loads((root / "meta/stats.json").read_text())
    for k in ("observation.state", "action"):
        if len(stats[k]["mean"]) != info["features"][k]["shape"][0]:
            fail(f"stats for {k} have the wrong width")
    print(f"ok: {info['total_episodes']} episodes, {info['total_frames']} frames, {len(info['features'])} features")


if __name__ == "__main__":
    main(sys.argv[1])
