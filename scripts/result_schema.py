#!/usr/bin/env python3
"""Write docs/result.schema.json, the result file's JSON Schema, from the pydantic models of
kincal_pin/result_schema.py (the one source). tests/test_result_schema.py checks that the
committed file equals what this writes: run it after changing a model.

    .venv/bin/python scripts/result_schema.py
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the models of this source tree, not an installed copy

from kincal_pin.io.files import atomic_write_text  # noqa: E402
from kincal_pin.result_schema import json_schema_text  # noqa: E402

OUT = ROOT / "docs" / "result.schema.json"

if __name__ == "__main__":
    print(f"wrote {atomic_write_text(OUT, json_schema_text(), overwrite=True)}")
