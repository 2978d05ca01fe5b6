"""`python -m roshi_engine.service.job_worker`: run one engine job (service.jobs) in this process.

Reads {"kind", "args"} as one JSON line on stdin; writes progress/result/error JSON lines on
stdout; exits 0 (done), 1 (failed), 2 (bad input) or 3 (cancelled)."""

from __future__ import annotations

import json
import sys


def main() -> int:
    line = sys.stdin.readline()
    out = sys.stdout

    def emit(obj: dict) -> None:
        out.write(json.dumps(obj) + "\n")
        out.flush()

    try:
        job = json.loads(line)
        kind, args = str(job["kind"]), dict(job.get("args") or {})
    except (ValueError, KeyError, TypeError) as e:
        emit({"type": "error", "message": f"bad job line: {e}", "input": True})
        return 2
    # progress lines must be the only thing on stdout: library prints go to stderr
    sys.stdout = sys.stderr
    from roshi_engine.service.jobs import run_job_function
    return run_job_function(kind, args, emit)


if __name__ == "__main__":
    sys.exit(main())
