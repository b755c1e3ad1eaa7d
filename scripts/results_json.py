"""The scripts' one writer of result files."""
import json
import os


def write_json(path, document):
    """`document` with `schema_version: 1`, written atomically to `path`."""
    with open(path + ".tmp", "w") as fh:
        json.dump({"schema_version": 1, **document}, fh, indent=1)
    os.replace(path + ".tmp", path)
