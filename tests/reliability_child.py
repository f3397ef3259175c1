"""Run the ``real2sim`` CLI in this process, SIGKILLing it at a chosen file-system step.

    python tests/reliability_child.py --kill-at-rename K -- scene IN --out OUT/scene.xml

``--kill-at-rename K`` kills the process (SIGKILL, no clean-up) just before its K-th call
(0-based) of ``os.rename`` / ``os.replace``: the moves that publish an output. Used by
tests/test_reliability_faults.py to kill a run at every step of committing an output.
"""

import argparse
import os
import signal
import sys


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--kill-at-rename", type=int, default=None)
    ap.add_argument(
        "--count-renames",
        action="store_true",
        help="print the number of renames on exit (to stderr)",
    )
    ap.add_argument("rest", nargs=argparse.REMAINDER)
    a = ap.parse_args()
    argv = a.rest[1:] if a.rest[:1] == ["--"] else a.rest
    calls = [0]
    real = {"rename": os.rename, "replace": os.replace}

    def wrap(name):
        def f(*args, **kw):
            if a.kill_at_rename is not None and calls[0] == a.kill_at_rename:
                os.kill(os.getpid(), signal.SIGKILL)
            calls[0] += 1
            return real[name](*args, **kw)

        return f

    os.rename, os.replace = wrap("rename"), wrap("replace")
    from real2sim.cli import main as cli_main

    try:
        return cli_main(argv)
    finally:
        if a.count_renames:
            print(f"renames={calls[0]}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
