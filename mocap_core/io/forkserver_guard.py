"""Imported by the isolation's forkserver only (a preload module, see isolated.py): the
forkserver then ends when the process that started it does, even one killed with ``kill -9``,
and its children (which die with the forkserver) with it. The starting process names itself
in ``PARENT_ENV``, so a forkserver whose parent died while it was still importing exits too.
Never import it anywhere else: it would tie the importing process's life to its parent's."""

import os

from mocap_core.io.isolated_process import die_with_parent

PARENT_ENV = "MOCAP_FILL_FORKSERVER_PARENT"

die_with_parent(int(os.environ[PARENT_ENV]) if os.environ.get(PARENT_ENV, "").isdigit() else None)
