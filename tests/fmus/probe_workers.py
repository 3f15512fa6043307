"""Probe workers whose ending is known, for the kit's probe-process tests (tdpa.kit.probe)."""
from __future__ import annotations

import ctypes
import json
import os
import sys
import time


def answer(job_file: str, result_file: str) -> None:
    job = json.loads(open(job_file).read())
    print("kit-probe: answering", file=sys.stderr, flush=True)
    with open(result_file, "w") as f:
        json.dump({"twice": 2 * job["x"], "pid": os.getpid()}, f)
    os._exit(0)


def hang(job_file: str, result_file: str) -> None:
    print("kit-probe: waiting for nothing", file=sys.stderr, flush=True)
    time.sleep(600)


def segfault(job_file: str, result_file: str) -> None:
    print("kit-probe: reading address 0", file=sys.stderr, flush=True)
    ctypes.string_at(0)


def exit_3(job_file: str, result_file: str) -> None:
    print("the last words", flush=True)
    sys.exit(3)
