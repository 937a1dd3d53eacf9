"""Imported by the isolation's forkserver only (a preload module, see isolated.py): the
forkserver then ends when the process that started it does, even one killed with ``kill -9``,
and its children (which die with the forkserver) with it. Never import it anywhere else: it
would tie the importing process's life to its parent's."""

from mocap_core.io.isolated_process import die_with_parent

die_with_parent()
