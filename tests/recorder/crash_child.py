"""The process a crash test kills: the recorded SITL flight (tests/recorder/flights.py),
which at ``T_S`` of stack time prints the recorder's counts as one JSON line and then
waits (for the kill -9) without running the stack further.

    python -m tests.recorder.crash_child RECORD_DIR T_S
"""
from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path

from tests.recorder.flights import fly_recorded


def _report_and_wait(stack) -> None:
    w = stack.nodes["record"].writer
    print(json.dumps({"t_ns": stack.now_ns(), "written": w.count, "durable": w.durable,
                      "path": str(w.path)}), flush=True)
    while True:
        time.sleep(1.0)


def main() -> None:
    logging.basicConfig(level=logging.WARNING)
    fly_recorded(Path(sys.argv[1]), 30.0, midway=(float(sys.argv[2]), _report_and_wait))


if __name__ == "__main__":
    main()
