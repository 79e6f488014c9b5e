"""Run many ``copa`` command lines fast: import ``experiments.cli`` once, then fork one child per
command line, which runs exactly what ``python -m experiments.cli ARGS`` runs (``main(argv)``; an
uncaught exception prints its traceback and exits 1) with its own stdout/stderr, exit code and a
timeout (the child's whole process group is killed). Used by ``test_bad_values.py``.

stdin: JSON {"cases": {id: [arg, ...]}, "timeout_s": S, "parallel": N}; stdout: JSON
{id: {"rc", "stderr", "timed_out"}}.
"""

import json
import os
import signal
import sys
import tempfile
import time
import traceback

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))  # the repo

import experiments.cli  # noqa: E402 - imported once, before the forks

experiments.cli.build_parser()  # and every command module it imports


def child(argv, out_path):
    os.setsid()
    fd = os.open(out_path, os.O_WRONLY | os.O_TRUNC)
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(fd, 2)
    sys.stdout = os.fdopen(1, "w", closefd=False)
    sys.stderr = os.fdopen(2, "w", closefd=False)
    sys.argv = ["copa", *argv]
    try:
        rc = experiments.cli.main(argv)
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except BaseException:  # what the interpreter does with an uncaught exception
        traceback.print_exc()
        rc = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(rc or 0) & 0xFF)


def main():
    job = json.load(sys.stdin)
    timeout_s, parallel = float(job["timeout_s"]), int(job["parallel"])
    pending = list(job["cases"].items())
    running = {}  # pid -> (id, path, t0)
    results = {}
    tmp = tempfile.mkdtemp(prefix="copa-cli-walk-")
    while pending or running:
        while pending and len(running) < parallel:
            cid, argv = pending.pop(0)
            path = os.path.join(tmp, f"{len(results) + len(running)}.err")
            open(path, "w").close()
            pid = os.fork()
            if pid == 0:
                child(argv, path)
            running[pid] = (cid, path, time.monotonic())
        time.sleep(0.005)
        for pid, (cid, path, t0) in list(running.items()):
            done, status = os.waitpid(pid, os.WNOHANG)
            timed_out = False
            if not done and time.monotonic() - t0 > timeout_s:
                try:
                    os.killpg(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                done, status = os.waitpid(pid, 0)
                timed_out = True
            if done:
                with open(path, errors="replace") as f:
                    err = f.read()
                results[cid] = {"rc": os.waitstatus_to_exitcode(status), "stderr": err[-4000:],
                                "timed_out": timed_out}
                del running[pid]
    json.dump(results, sys.stdout)


if __name__ == "__main__":
    main()
