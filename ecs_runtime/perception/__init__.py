"""The robot PC's perception: camera cloud -> model input (cloud), scanner cloud -> measured contact line (labeler).
The data set builds its inputs and labels with the same functions, so training and servoing see the same features.

open3d is imported where it is used, not when these modules are: its import is most of a job's start-up (~0.8 s
here: its C++ core and, through open3d.visualization, plotly and dash). A job that will need it calls
`import_early("open3d")` once its own CPU work is done, so the import runs on a thread of its own while the job waits
for the stack's heartbeats and the arm (started sooner, it held the GIL under the job's goal and model loading and
slowed them by about as long as it took); the first use waits for it if it is not done, and so must the job's exit
(join the thread it returns): an interpreter that exits while open3d loads its C++ core aborts ("terminate called
without an active exception", exit 134, or exit 1 after open3d's own messages), and one that is already shutting
down refuses the atexit hooks the import registers."""
from __future__ import annotations

import importlib
import threading


def import_early(*modules: str) -> threading.Thread:
    def load():
        for name in modules:
            try:
                importlib.import_module(name)
            except ImportError:  # said by the first use's own import, where a job can report it
                pass
    thread = threading.Thread(target=load, name="import-early")  # not a daemon: see above
    thread.start()
    return thread
