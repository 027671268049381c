"""Run ``pdsc`` from another source tree of this repository, not from the editable install.

Run: ``.venv/bin/python benchmarks/run_tree.py TREE study ...`` (what ``bench_main_job.py
--baseline`` runs in a ``git worktree`` of an earlier commit). The editable install puts an
import hook ahead of ``sys.path`` that would load this checkout's ``pdsc`` whatever the path
says: it is taken out, in this process and (the code runs again in them) in spawned workers.
A tree uses a compiled module only if its ``pdsc/`` holds one: its own build, or the one
``bench_main_job.py --baseline`` copies in for a commit with this checkout's C++ sources.
"""

import sys

TREE = sys.argv[1]
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__module__]
if TREE not in sys.path:
    sys.path.insert(0, TREE)

if __name__ == "__main__":
    import pdsc

    if not pdsc.__file__.startswith(TREE):
        sys.exit(f"run_tree: pdsc was imported from {pdsc.__file__}, not from {TREE}")
    from pdsc.cli import main

    sys.exit(main(sys.argv[2:]))
